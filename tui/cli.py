"""tui's subcommands: `study` (the participant app) and `replay` (scripts through the real app, headless)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    study = subparsers.add_parser(
        "study",
        help="run the study app for one participant (in this terminal, e.g. over SSH)",
        description="Run the participant study app. Keys: Tab/shift+Tab move between controls, ←/→ move a "
        "slider (shift: faster), Enter opens a list, s simulates, l loads an earlier design, n moves on, "
        "ctrl+q saves and quits (the same ID resumes).",
    )
    study.add_argument("--config", metavar="FILE", help="study config TOML (default: the embedded data/study.toml)")
    study.add_argument("--data", metavar="DIR", help="data folder (default: the config's data_dir)")
    study.add_argument("--participant", metavar="ID", help="participant ID (skips the ID prompt)")
    study.add_argument("--no-preview", action="store_true", help="draw no robot pictures (text summary only)")
    study.set_defaults(handler=run_study)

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


def _load_config(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from evorobogami.study.config import load_config

    overrides = {"data_dir": Path(args.data)} if args.data else None
    return load_config(args.config, overrides=overrides)


def run_study(args: argparse.Namespace) -> int:
    # textual-image asks the terminal which image protocol it speaks when imported: before the app starts.
    import textual_image.widget  # noqa: F401
    from evorobogami.study.errors import StudyError
    from evorobogami.study.participant import validate_participant_id
    from evorobogami.study.protocol import StudySession
    from evorobogami.tui.app import StudyApp
    from evorobogami.tui.rendering import PreviewRenderer
    from evorobogami.tui.simulation import SimulationRunner

    config = _load_config(args)
    if args.participant is not None:
        validate_participant_id(args.participant)
    # textual-serve runs the app over pipes with its web driver (it sets TEXTUAL_DRIVER); anything else needs a tty.
    if not os.environ.get("TEXTUAL_DRIVER") and not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise StudyError("the study app needs a terminal (over SSH, connect with ssh -t)")
    session = StudySession.open(config, args.participant) if args.participant is not None else None
    renderer = PreviewRenderer(enabled=not args.no_preview)
    app: StudyApp | None = None
    try:
        with SimulationRunner() as runner:
            app = StudyApp(config, runner=runner, renderer=renderer, session=session)
            app.run()
    finally:
        if app is not None and app.session is not None:
            app.session.close()
        elif session is not None:
            session.close()
        renderer.close()
    if app.session is not None:
        print(f"Saved: {app.session.log_path} (the same participant ID continues where this session stopped)")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    import asyncio

    from evorobogami.study.errors import StudyError
    from evorobogami.study.replay import load_replay_script
    from evorobogami.tui.rendering import PreviewRenderer
    from evorobogami.tui.replay import replay_in_app
    from evorobogami.tui.simulation import SimulationRunner

    if args.step_timeout is not None and not (0 < args.step_timeout < float("inf")):
        raise StudyError(f"--step-timeout must be a positive number of seconds, got {args.step_timeout:g}")
    config = _load_config(args)
    scripts = [load_replay_script(path) for path in args.scripts]  # every script checked before any runs
    renderer = PreviewRenderer(enabled=not args.no_preview)
    mismatched = 0
    try:
        with SimulationRunner() as runner:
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
