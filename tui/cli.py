"""tui's subcommands: `study` (the participant app), `serve` (it in browsers) and `replay` (scripts, headless)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

MAX_PORT = 65535
MAX_STEP_TIMEOUT_S = 7 * 24 * 3600.0  # a week: past that a step is not slow, it hangs

def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    study = subparsers.add_parser(
        "study",
        help="run the study app for one participant (in this terminal, e.g. over SSH)",
        description="Run the participant study app (a terminal of at least 80x24). Keys: Tab/shift+Tab move "
        "between controls, ←/→ move a slider (shift: faster), Enter opens a list, s simulates, l loads an "
        "earlier design, n moves on, ctrl+q saves and quits (the same ID resumes). SIGTERM/SIGHUP save and "
        "quit too; unexpected errors go to errors.log in the data folder.",
    )
    study.add_argument("--config", metavar="FILE", help="study config TOML (default: the embedded data/study.toml)")
    study.add_argument("--data", metavar="DIR", help="data folder (default: the config's data_dir)")
    study.add_argument("--participant", metavar="ID", help="participant ID (skips the ID prompt)")
    study.add_argument("--no-preview", action="store_true", help="draw no robot pictures (text summary only)")
    study.set_defaults(handler=run_study)

    serve = subparsers.add_parser(
        "serve",
        help="serve the study app to browsers (textual-serve; one app process per participant in the study)",
        description="Serve the study app over HTTP with textual-serve: participant IDs from study links or typed "
        "(the config's participant_id_from), a waiting room past max_participants_at_once, a completion code. "
        "Put it behind a TLS reverse proxy on the internet (docs/study/online.md), then give --public-url.",
    )
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1; "
                       "another than loopback needs --public)")
    serve.add_argument("--port", type=int, default=8000, help="port, 1-65535, or 0 for a free one (default: 8000)")
    serve.add_argument("--public", action="store_true",
                       help="allow a --host that is not loopback: anyone who can reach the port can take part")
    serve.add_argument("--public-url", metavar="URL", help="the address browsers open, e.g. the proxy's https://...; "
                       "needed with --public")
    serve.add_argument("--config", metavar="FILE", help="study config TOML (default: the embedded data/study.toml)")
    serve.add_argument("--data", metavar="DIR", help="data folder (default: the config's data_dir)")
    serve.add_argument("--no-preview", action="store_true", help="draw no robot pictures (text summary only)")
    serve.set_defaults(handler=run_serve)

    replay = subparsers.add_parser(
        "replay",
        help="drive the real study app headless from replay scripts (writes what a live participant would)",
    )
    replay.add_argument("scripts", nargs="+", metavar="SCRIPT.json", help="replay script(s), run one after another")
    replay.add_argument("--data", metavar="DIR", required=True, help="data folder to write to")
    replay.add_argument("--config", metavar="FILE", help="study config TOML (default: the embedded data/study.toml)")
    replay.add_argument("--no-preview", action="store_true", help="draw no pictures (faster; the data is the same)")
    replay.add_argument(
        "--step-timeout", type=float, metavar="S",
        help="give up when one step makes no progress for S seconds (a hang; default 300 + 20 x the simulation "
        "duration); a busy machine only makes a replay slower",
    )
    replay.set_defaults(handler=run_replay)

    from evorobogami.tui.monitor.cli import register as register_monitor

    register_monitor(subparsers)  # the experimenter's monitor (tui/monitor/)


def _load_config(args: argparse.Namespace):
    from evorobogami.study.config import load_config

    overrides = {"data_dir": Path(args.data)} if args.data else None
    return load_config(args.config, overrides=overrides)


STARTING_TEXT = "Starting the EvoRobogami study…"


def run_study(args: argparse.Namespace) -> int:
    # textual-serve runs the app over pipes with its web driver (it sets TEXTUAL_DRIVER); anything else needs a tty.
    web = bool(os.environ.get("TEXTUAL_DRIVER"))
    if not web and sys.stdout.isatty():
        # The first words on the terminal, a second or more before the first screen (the imports, the simulator's
        # process): the login is not a blank screen meanwhile. The app's screen replaces the line.
        print(STARTING_TEXT, flush=True)
    from evorobogami.study.errors import SessionLockedError, StudyCompleteError, StudyError
    from evorobogami.study.participant import validate_participant_id
    from evorobogami.study.protocol import Stage, StudySession

    config = _load_config(args)
    if args.participant is not None:
        validate_participant_id(args.participant)
    if not web and not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise StudyError("the study app needs a terminal (over SSH, connect with ssh -t)")
    if not web and 0 in _terminal_size():
        # `ssh -tt` from a non-terminal: a pty with no size (textual-image's probe divides by it).
        raise StudyError("this connection has no window size; connect with ssh -t from a terminal window")
    _import_image_support()
    from evorobogami.tui.app import STUDY_TITLE
    from evorobogami.tui.terminal import install_paste_guard, set_title

    if not web:
        set_title(sys.stdout, STUDY_TITLE)  # after the image probe, which tmux takes as the title
    install_paste_guard()
    session = None
    if args.participant is not None:
        try:
            session = StudySession.open(config, args.participant)
        except SessionLockedError:
            session = None  # the app offers to take over
        except StudyCompleteError as exc:  # said as the welcome screen says it: no data folder's path
            from evorobogami.tui.screens.welcome import participant_message

            print(participant_message(exc, args.participant), file=sys.stderr)
            return 2
    try:
        app = _run_app(config, args, session)
    except Exception as exc:
        from evorobogami.tui.app import write_error_log
        from evorobogami.tui.screens.notices import SOMETHING_WENT_WRONG

        write_error_log(config, exc, args.participant)
        print(SOMETHING_WENT_WRONG, file=sys.stderr)
        return 1
    if app.failed:
        from evorobogami.tui.screens.notices import SOMETHING_WENT_WRONG

        print(SOMETHING_WENT_WRONG, file=sys.stderr)
        return 1
    if app.session is not None and not app.anything_stored:
        print("Nothing about you was stored: you did not agree to take part. Thank you.")
    elif app.session is not None:
        if app.session.stage is Stage.FINISHED:
            print("Thank you: the study is complete and your designs are saved.")
        else:
            print("Your designs are saved; connect again with the same participant ID to continue.")
    return 0


def _terminal_size() -> tuple[int, int]:
    try:
        size = os.get_terminal_size(sys.stdout.fileno())
    except OSError:
        return (0, 0)
    return (size.columns, size.lines)


def _import_image_support() -> None:
    """Import textual-image, which asks the terminal for its image protocol and cell size on import.

    Before the app starts, and quietly: a terminal that does not answer (e.g.
    under `script` with no input) only means half-block pictures, not a
    warning with a traceback on the participant's screen.
    """
    import logging

    logging.getLogger("textual_image").setLevel(logging.CRITICAL)
    import textual_image.widget  # noqa: F401


def _run_app(config, args: argparse.Namespace, session):
    from evorobogami.tui.app import StudyApp
    from evorobogami.tui.rendering import PreviewRenderer
    from evorobogami.tui.simulation import SimulationRunner

    renderer = PreviewRenderer(enabled=not args.no_preview, warm_up=False)  # the app warms it after its first screen
    app: StudyApp | None = None
    try:
        with SimulationRunner() as runner:
            app = StudyApp(
                config, runner=runner, renderer=renderer, session=session,
                participant_id=args.participant, handle_signals=True,
            )
            app.run()
    finally:
        if app is not None and app.session is not None:
            app.session.close()
        elif session is not None:
            session.close()
        renderer.close()
    return app


def run_serve(args: argparse.Namespace) -> int:
    from evorobogami.tui.serve import run_serve as serve

    return serve(args)


def run_replay(args: argparse.Namespace) -> int:
    import asyncio

    from evorobogami.study.errors import StudyError
    from evorobogami.study.replay import load_replay_script
    from evorobogami.tui.rendering import PreviewRenderer
    from evorobogami.tui.replay import replay_in_app
    from evorobogami.tui.simulation import SimulationRunner

    if args.step_timeout is not None and not (0 < args.step_timeout <= MAX_STEP_TIMEOUT_S):
        raise StudyError(f"--step-timeout must be in (0, {MAX_STEP_TIMEOUT_S:g}] seconds, got {args.step_timeout:g}")
    config = _load_config(args)
    scripts = [load_replay_script(path) for path in args.scripts]  # every script checked before any runs
    renderer = PreviewRenderer(enabled=not args.no_preview)
    mismatched = 0
    try:
        with SimulationRunner() as runner:
            runner.wait_until_ready()  # a replay's step timeout is not spent on the worker's start
            for script in scripts:
                report = asyncio.run(replay_in_app(script, config, runner=runner, renderer=renderer,
                                                   step_timeout_s=args.step_timeout))
                label = " (synthetic)" if script.synthetic else ""
                resumed = ", resumed" if report.resumed else ""
                print(f"{script.participant}{label}: {report.simulations} simulations saved{resumed}")
                for env, values in report.fitness.items():
                    shown = ", ".join("failed" if v is None else f"{v:+.3f}" for v in values)
                    print(f"  {env}: fitness {shown}")
                for warning in report.warnings:
                    print(f"  warning: {warning}", file=sys.stderr)
                for mismatch in report.mismatches:
                    print(f"  differs from the script's expected results: {mismatch}", file=sys.stderr)
                mismatched += bool(report.mismatches)
    finally:
        renderer.close()
    return 1 if mismatched else 0
