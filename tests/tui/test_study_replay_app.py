"""The replay through the real app (Pilot) on a busy machine, and its guard against a real hang (issue 15).

Real parts: the Textual app headless, the simulator in the app's worker process, the capture log, and real
CPU-bound processes that keep every core busy while the replay runs.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from evorobogami.study.config import load_config
from evorobogami.study.log import read_events
from evorobogami.study.replay import load_replay_script, replay_script_from_dict, run_replay_headless
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.replay import ReplayStalledError, default_step_timeout_s, replay_in_app
from evorobogami.tui.simulation import SimulationRunner

DEMO_SCRIPT = Path(__file__).resolve().parents[2] / "data" / "replays" / "demo.json"
SIM_SECONDS = 0.5
# Each burner ends by itself after this long, should the test die before it stops them.
BURN_LIMIT_S = 600
# The replay guard's test: long enough for any step before its hung simulation, under the suite's load.
GUARD_S = 20.0
BURN = "import time\nend = time.monotonic() + {limit}\nwhile time.monotonic() < end:\n    pass\n"


def simulations(log: Path) -> list[tuple]:
    events, warnings = read_events(log)
    assert warnings == []
    return [(e["environment"], e["version"], json.dumps(e["design"]), e["genome"], e["result"]["fitness"])
            for e in events if e["event"] == "simulation"]


@pytest.mark.slow
def test_a_replay_on_a_busy_machine_saves_what_a_quiet_run_saves(tmp_path: Path, short_replay_script) -> None:
    script = load_replay_script(short_replay_script("busy"))
    burners = [subprocess.Popen([sys.executable, "-c", BURN.format(limit=BURN_LIMIT_S)])
               for _ in range(os.cpu_count() or 2)]
    try:
        with SimulationRunner() as runner:
            config = load_config(overrides={"data_dir": tmp_path / "busy", "simulation_duration_s": SIM_SECONDS})
            report = asyncio.run(replay_in_app(script, config, runner=runner, renderer=PreviewRenderer(enabled=False)))
        assert all(burner.poll() is None for burner in burners)  # the cores were busy all along
    finally:
        for burner in burners:
            burner.kill()
            burner.wait(timeout=30)
    quiet = run_replay_headless(
        script, load_config(overrides={"data_dir": tmp_path / "quiet", "simulation_duration_s": SIM_SECONDS}))
    assert report.mismatches == [] and report.fitness == quiet.fitness
    assert report.simulations == quiet.simulations == 4
    busy_log = simulations(tmp_path / "busy" / "participants" / "busy" / "events.jsonl")
    assert busy_log == simulations(tmp_path / "quiet" / "participants" / "busy" / "events.jsonl")


@pytest.mark.slow
def test_the_guard_says_what_the_app_was_doing(tmp_path: Path) -> None:
    script = replay_script_from_dict({
        "format": "evorobogami-replay", "format_version": 1, "participant": "slow", "practice": [{"simulate": True}],
        "environments": {"ground": [], "sine": [], "valley": []},
    })
    config = load_config(overrides={"data_dir": tmp_path, "simulation_duration_s": 2.0})
    with SimulationRunner() as runner:
        runner.wait_until_ready()
        # A hung simulator: its (real) worker process stopped, so the practice's simulation never comes back and
        # the guard fires while it "runs". Stopped, it takes no CPU, so the steps before it are not slowed by it;
        # the guard is long enough for each of them beside another xdist worker and the wheel check (the step into
        # the practice takes about 1.7 s on a quiet machine and over 4 s beside three busy processes).
        workers = list(runner._executor._processes.values())
        for worker in workers:
            os.kill(worker.pid, signal.SIGSTOP)
        try:
            with pytest.raises(ReplayStalledError) as caught:
                asyncio.run(replay_in_app(script, config, runner=runner, renderer=PreviewRenderer(enabled=False),
                                          step_timeout_s=GUARD_S))
        finally:
            for worker in workers:
                worker.kill()
    assert re.fullmatch(
        r"replay slow: no progress for \d+ s waiting for the simulation's record to be saved \(--step-timeout 20 s\); "
        r"the app: screen \w+Screen; simulation in practice running for \d+ s; workers: \S+ running; "
        r"0 simulations saved by this app", str(caught.value)), str(caught.value)
    assert default_step_timeout_s(30.0) == 900.0


def test_cli_refuses_a_step_timeout_that_is_not_positive(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from evorobogami.cli import main

    assert main(["replay", str(DEMO_SCRIPT), "--data", str(tmp_path), "--step-timeout", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--step-timeout must be in (0, 604800] seconds, got 0" in err


async def test_settling_asks_again_when_a_widget_is_removed_before_it_answers(tmp_path: Path, runner) -> None:
    """Pilot's wait counts an answer from every widget on screen; one removed before it answered (the footer's
    keys recomposed, a row rebuilt) never does. The replay asks again of the widgets there now, not waiting out
    its whole guard (a tutorial replay once sat 10 minutes, idle, after the session opened)."""
    from textual.widgets import Static

    from evorobogami.tui.app import StudyApp
    from evorobogami.tui.replay import SETTLE_TRY_S, PilotActions

    config = load_config(overrides={"data_dir": tmp_path})
    script = replay_script_from_dict({
        "format": "evorobogami-replay", "format_version": 1, "participant": "settle",
        "environments": {"ground": [], "sine": [], "valley": []},
    })
    app = StudyApp(config, runner=runner, renderer=PreviewRenderer(enabled=False))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        doomed = Static("goes away")
        await app.screen.mount(doomed)
        await pilot.pause()
        actions = PilotActions(app, pilot, script, step_timeout_s=60.0)
        settling = asyncio.create_task(actions.settled("a test"))
        await asyncio.sleep(0)  # the wait has asked every widget, the doomed one too
        doomed.remove()
        started = asyncio.get_running_loop().time()
        await asyncio.wait_for(settling, timeout=SETTLE_TRY_S + 10)
        assert asyncio.get_running_loop().time() - started < SETTLE_TRY_S + 10


def test_an_error_in_the_app_ends_the_replay_at_once_naming_it(tmp_path: Path, runner,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """An unexpected error shows the error screen, which never goes away: the replay stops on it with the error in
    one line, instead of waiting out its guard (900 s for 30 s walks) for a screen that cannot come."""
    import time

    from evorobogami.tui.replay import ReplayAppError
    from evorobogami.tui.widgets.tutorial_guide import TutorialGuide

    def broken_advance(self: TutorialGuide) -> None:  # a fault injected where the tutorial turns its page
        raise RuntimeError("the guide broke")

    monkeypatch.setattr(TutorialGuide, "advance", broken_advance)
    script = replay_script_from_dict({
        "format": "evorobogami-replay", "format_version": 1, "participant": "fails",
        "environments": {"ground": [], "sine": [], "valley": []},
    })
    config = load_config(overrides={"data_dir": tmp_path})
    started = time.monotonic()
    with pytest.raises(ReplayAppError) as caught:
        asyncio.run(replay_in_app(script, config, runner=runner, renderer=PreviewRenderer(enabled=False),
                                  step_timeout_s=300.0))
    assert time.monotonic() - started < 60  # not the guard's 300 s
    assert re.fullmatch(r"replay fails: the app failed while waiting for .+ \(RuntimeError: the guide broke; the "
                        r"traceback is in errors.log in the data folder\)", str(caught.value)), str(caught.value)
    assert "RuntimeError: the guide broke" in (tmp_path / "errors.log").read_text(encoding="utf-8")


@pytest.mark.parametrize("obstacle", ["button ignores clicks", "list open over it"])
async def test_a_click_that_came_to_nothing_is_made_again(tmp_path: Path, runner, small_config, obstacle) -> None:
    """A Next clicked while the button ignores clicks (Textual's button does for 0.2 s after a press; here for
    1 s), or with the earlier-designs list open over it (found in replays), comes to nothing: the app is idle on
    the same screen. The replay closes the list, choosing nothing, and clicks again, as a person would, instead
    of waiting out its guard; the stage moves on once, with one simulation saved and the design unchanged."""
    from textual.widgets import Button, Select

    from evorobogami.study.protocol import StudySession
    from evorobogami.tui.app import StudyApp
    from evorobogami.tui.replay import PilotActions
    from evorobogami.tui.screens.designer import DesignerScreen

    config = small_config(tmp_path, simulation_duration_s=SIM_SECONDS, simulations_per_environment=1)
    session = StudySession.open(config, "lost-click")
    session.accept_consent()
    session.finish_tutorial()
    session.finish_practice()
    script = replay_script_from_dict({"format": "evorobogami-replay", "format_version": 1,
                                      "participant": "lost-click", "environments": {"ground": []}})
    app = StudyApp(config, runner=runner, renderer=PreviewRenderer(enabled=False), session=session)
    async with app.run_test(size=(100, 30)) as pilot:
        actions = PilotActions(app, pilot, script, step_timeout_s=GUARD_S)
        screen = await actions.designer()
        await actions.simulate()
        where = session.environment_index
        next_button = screen.query_one("#next", Button)
        design = screen.design
        if obstacle == "button ignores clicks":
            next_button.add_class("-active")  # as just pressed: the first click is ignored
            screen.set_timer(1.0, lambda: next_button.remove_class("-active"))
        else:
            screen.query_one("#load", Select).expanded = True
            await pilot.pause()
            assert app.get_widget_at(*next_button.region.offset)[0] is not next_button  # the list covers it
        await asyncio.wait_for(actions.move_on(), timeout=GUARD_S)
        assert session.history("ground")[-1].design == design  # nothing loaded on the way
        assert session.environment_index == where + 1 and app.screen is not screen
        assert isinstance(app.screen, DesignerScreen) and app.simulations_recorded == 1
    events, _ = read_events(tmp_path / "participants" / "lost-click" / "events.jsonl")
    ends = [e for e in events if e["event"] == "environment_end"]
    assert len(ends) == 1 and ends[0]["simulations"] == 1
