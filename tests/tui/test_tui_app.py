"""The study app through Textual's Pilot: the whole protocol, bad IDs, resume, controls, replay, CLI errors.

Real parts throughout: the real app headless, the real simulator in the app's
worker process (0.5 s simulations), the real capture log. Pictures are off
(``PreviewRenderer(enabled=False)``) except in the one test that checks the
walk is played.
"""

from __future__ import annotations

import asyncio
import json
import re
from pathlib import Path

import pytest
from pilots import wait_for, wait_for_screen
from textual.widgets import Button, Input, Select, Static

from evorobogami.sim.design import get_allele, neutral_design
from evorobogami.sim.environments import load_environment
from evorobogami.sim.morphology import build_morphology
from evorobogami.study.config import load_config
from evorobogami.study.errors import StudyError
from evorobogami.study.log import iso_to_epoch, read_events
from evorobogami.study.protocol import Stage, StudySession
from evorobogami.study.replay import load_replay_script, run_replay_headless
from evorobogami.tui.app import StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.replay import replay_in_app
from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.screens.consent import ConsentScreen
from evorobogami.tui.screens.designer import NOT_SIMULATED_TEXT
from evorobogami.tui.screens.finish import FinishScreen
from evorobogami.tui.screens.practice import PracticeScreen
from evorobogami.tui.screens.task import TaskScreen
from evorobogami.tui.screens.tutorial import TutorialScreen
from evorobogami.tui.screens.welcome import WelcomeScreen
from evorobogami.tui.widgets.allele_controls import AlleleControls, AlleleSlider
from evorobogami.tui.widgets.environment_panel import LOAD_PROMPT
from evorobogami.tui.widgets.robot_view import RobotView
from evorobogami.tui.widgets.tutorial_guide import GUIDE_TEXT_MAX_LINES, TutorialGuide

DEMO_SCRIPT = Path(__file__).resolve().parents[2] / "data" / "replays" / "demo.json"
SIM_SECONDS = 0.5


def make_app(config, runner, session=None, renderer=None) -> StudyApp:
    return StudyApp(config, runner=runner, renderer=renderer or PreviewRenderer(enabled=False), session=session)


async def type_id(pilot, participant: str) -> None:
    field = pilot.app.screen.query_one("#participant-id", Input)
    field.value = ""
    await pilot.click("#participant-id")
    await pilot.press(*participant)


async def simulate(pilot) -> None:
    app = pilot.app
    before = app.simulations_recorded
    await pilot.press("s")
    await wait_for(pilot, lambda: app.simulations_recorded > before and not app.screen.running)


def footer_keys(screen) -> set[tuple[str, str]]:
    """(key, description) of what the screen's footer draws now (its FooterKey widgets, not the bindings)."""
    from textual.widgets._footer import FooterKey

    return {(key.key, str(key.description)) for key in screen.query(FooterKey) if not key.disabled}


def error_text(screen) -> str:
    return str(screen.query_one("#participant-error", Static).render())


# ---------------------------------------------------------------- the protocol


@pytest.mark.slow
async def test_whole_protocol_writes_every_step(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    app = make_app(config, runner)
    async with app.run_test(size=(80, 24)) as pilot:
        assert isinstance(app.screen, WelcomeScreen)
        await type_id(pilot, "P01")
        await pilot.press("enter")  # Enter on a valid ID goes on, to consent
        await wait_for_screen(pilot, ConsentScreen)
        assert config.consent_text.splitlines()[1] in str(app.screen.query_one("#consent-text", Static).render())
        await pilot.click("#accept")
        await wait_for_screen(pilot, TutorialScreen)
        while isinstance(app.screen, TutorialScreen):  # page through; "]" on the last page starts the practice
            await pilot.press("right_square_bracket")
            await pilot.pause()
        await wait_for_screen(pilot, PracticeScreen)
        session = app.session
        assert session.stage is Stage.PRACTICE

        await simulate(pilot)
        await simulate(pilot)
        assert len(session.history("practice")) == 2  # unlimited in practice
        await pilot.press("n")
        await wait_for_screen(pilot, ConfirmScreen)
        await pilot.press("y")
        await wait_for_screen(pilot, TaskScreen)

        seen = []
        for index, env in enumerate(session.environment_order):
            screen = app.screen
            assert screen.env == env == session.current_environment
            seen.append(env)
            await wait_for(pilot, lambda s=screen: "2 of 2 left" in str(s.query_one("#budget", Static).render()))
            assert screen.design == neutral_design()
            await simulate(pilot)
            await simulate(pilot)
            assert "0 of 2 left" in str(screen.query_one("#budget", Static).render())
            assert screen.query_one("#simulate", Button).disabled
            await pilot.press("s")  # refused: budget spent
            await pilot.pause()
            assert len(session.history(env)) == 2
            label = "Finish the study" if index == len(session.environment_order) - 1 else "Next environment"
            assert str(screen.query_one("#next", Button).label) == label
            await pilot.click("#next")  # budget spent: no confirm dialog
            await wait_for(pilot, lambda s=screen: app.screen is not s)
        assert set(seen) == {"ground", "sine", "valley"}
        assert isinstance(app.screen, FinishScreen)
        summary = str(app.screen.query_one("#finish-summary", Static).render())
        assert "designs and results are saved" in summary and summary.count("2 simulations") == 3
        assert str(tmp_path) not in summary  # no path on a participant's screen
        await pilot.click("#finish-quit")

    events, warnings = read_events(tmp_path / "participants" / "P01" / "events.jsonl")
    assert warnings == []
    kinds = [e["event"] for e in events]
    assert kinds[:4] == ["consent", "session_start", "tutorial_end", "practice_start"]
    assert kinds.count("simulation") == 2 + 3 * 2 and kinds.count("environment_start") == 3
    assert kinds[-2:] == ["session_end", "session_close"]
    sims = [e for e in events if e["event"] == "simulation"]
    assert [e["environment"] for e in sims] == ["practice"] * 2 + [env for env in seen for _ in range(2)]
    for event in sims:
        assert len(event["genome"]) == 53 and event["design"]["schema_version"] == 1
        assert event["result"]["sim_seconds"] == pytest.approx(SIM_SECONDS)
    with pytest.raises(StudyError, match="complete"):
        StudySession.open(config, "P01")


@pytest.mark.slow
async def test_bad_ids_get_their_message_on_screen(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    holder = StudySession.open(config, "busy")  # another process's session, as far as the app can tell
    holder.accept_consent()
    app = make_app(config, runner)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            for bad, message in [("", "empty"), ("../etc", "'.'"), ("a b", "' '"), ("é1", "ASCII letters"),
                                 ("P" * 65, "65 characters long (at most 64)")]:
                await type_id(pilot, bad)
                await pilot.click("#continue")
                await pilot.pause()
                assert isinstance(app.screen, WelcomeScreen)
                assert message in error_text(app.screen)
            await type_id(pilot, "busy")
            await pilot.press("enter")  # held elsewhere: checked at once, before the consent text
            await wait_for_screen(pilot, ConfirmScreen)
            question = str(app.screen.query_one("#confirm-question", Static).render())
            assert question.startswith("busy is open in another connection since ") and "Take over?" in question
            await pilot.press("n")  # no: refused, nothing taken over
            await wait_for_screen(pilot, WelcomeScreen)
            assert "open in another connection" in error_text(app.screen)
            assert app.session is None and holder._lock_fd is not None
            await type_id(pilot, "P-02_b")
            await pilot.press("enter")
            await wait_for_screen(pilot, ConsentScreen)
            await pilot.click("#accept")
            await wait_for_screen(pilot, TutorialScreen)
            await pilot.pause(0.1)
    finally:
        holder.close()
    assert not (tmp_path / "participants" / "..").resolve().joinpath("etc").exists()


async def test_a_pasted_id_of_3000_characters_is_refused_not_cut(tmp_path, runner, small_config):
    app = make_app(small_config(tmp_path), runner)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.click("#participant-id")
        app.screen.query_one("#participant-id", Input).insert_text_at_cursor("x" * 3000)  # as a paste inserts it
        await pilot.press("enter")
        await pilot.pause()
        assert isinstance(app.screen, WelcomeScreen) and app.session is None
        assert "3000 characters long (at most 64)" in error_text(app.screen)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
async def test_nothing_is_stored_before_consent_and_enter_agrees(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    app = make_app(config, runner)
    async with app.run_test(size=(80, 24)) as pilot:
        await type_id(pilot, "P30")
        await pilot.press("enter")
        await wait_for_screen(pilot, ConsentScreen)
        assert app.screen.focused is app.screen.query_one("#consent")  # the text has the focus (arrows scroll)
        # Nothing is stored yet: ctrl+q is offered as leaving, not as saving.
        assert footer_keys(app.screen) >= {("enter", "I agree: start"), ("ctrl+q", "Leave")}
        assert ("ctrl+q", "Save & quit") not in footer_keys(app.screen)
        assert not (tmp_path / "participants").exists() and not (tmp_path / "registry.jsonl").exists()
        await pilot.press("enter")  # Enter agrees from the text
        await wait_for_screen(pilot, TutorialScreen)
        await pilot.press("enter")  # a second Enter turns the guide's page (it does not skip the tutorial)
        await pilot.pause()
        assert isinstance(app.screen, TutorialScreen) and app.screen.query_one(TutorialGuide).page_index == 1
        assert ("ctrl+q", "Save & quit") in footer_keys(app.screen)  # once agreed, the designs are kept
        assert ("ctrl+q", "Leave") not in footer_keys(app.screen)
        assert app.session.participant_number == 1
        registry, _ = read_events(tmp_path / "registry.jsonl")
        assert [(e["participant"], e["number"]) for e in registry] == [("P30", 1)]
    events, warnings = read_events(tmp_path / "participants" / "P30" / "events.jsonl")
    assert warnings == [] and events[0]["event"] == "consent" and events[0]["consent_version"] == "1"
    assert [e["event"] for e in events].count("consent") == 1


@pytest.mark.slow
async def test_the_same_new_id_consented_elsewhere_first_is_asked_about_at_consent(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    app = make_app(config, runner)
    async with app.run_test(size=(80, 24)) as pilot:
        await type_id(pilot, "P31")
        await pilot.press("enter")
        await wait_for_screen(pilot, ConsentScreen)
        other = StudySession.open(config, "P31")  # a second connection with the same ID agrees first
        other.accept_consent()
        try:
            await pilot.press("enter")
            await wait_for_screen(pilot, ConfirmScreen)
            question = str(app.screen.query_one("#confirm-question", Static).render())
            assert question.startswith("P31 is open in another connection since ") and "Take over?" in question
            await pilot.press("n")
            await wait_for_screen(pilot, ConsentScreen)  # still here, holding nothing
        finally:
            other.close()
        await pilot.press("enter")  # the other connection has gone: this one goes on where it left off
        await wait_for_screen(pilot, TutorialScreen)
    kinds = [e["event"] for e in read_events(tmp_path / "participants" / "P31" / "events.jsonl")[0]]
    assert kinds == ["consent", "session_start", "session_close", "session_start", "session_close"]


@pytest.mark.slow
@pytest.mark.parametrize("size", [(80, 24), (100, 30)])
async def test_every_tutorial_page_leaves_every_control_in_view(tmp_path, runner, size, small_config):
    """A guide page of 6 lines squeezed the designer at 80x24 until Leg 6 was behind a scrollbar."""
    session = StudySession.open(small_config(tmp_path), "P32")
    session.accept_consent()
    app = make_app(small_config(tmp_path), runner, session=session)
    async with app.run_test(size=size) as pilot:
        await wait_for_screen(pilot, TutorialScreen)
        guide = app.screen.query_one(TutorialGuide)
        controls = app.screen.query_one(AlleleControls)
        assert len(app.screen.query("Collapsible")) == 6  # the sample design has six legs
        texts = []
        for index in range(len(guide.pages)):
            guide.page_index = index
            await pilot.pause()
            text = app.screen.query_one("#guide-text", Static)
            texts.append(str(text.render()))
            assert controls.max_scroll_y == 0, f"page {index + 1} hides controls"
            assert text.content_size.height <= GUIDE_TEXT_MAX_LINES, f"page {index + 1}"
            assert text.region.bottom <= app.screen.query_one("#guide-buttons").region.y  # not clipped
    said = " ".join(texts)
    # The tutorial names the legs as the rows do: the neutral robot's four, in their order, from the morphology.
    neutral = build_morphology(neutral_design())
    assert "'Leg 1 · front left'" in said and "yellow" in said
    assert "4 legs: " + ", ".join(neutral.leg_position(leg) for leg in range(4)) in said
    assert f"'{LOAD_PROMPT}' (key l)" in said and "Load earlier design" not in said  # the control's own label


@pytest.mark.slow
async def test_resume_same_environment_budget_and_design(tmp_path, runner, small_config):
    config = small_config(tmp_path, simulations_per_environment=4)
    session = StudySession.open(config, "P03")
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        assert isinstance(app.screen, ConsentScreen)  # the ID came from the command line
        await pilot.click("#accept")
        await wait_for_screen(pilot, TutorialScreen)
        await pilot.press("n")
        await wait_for_screen(pilot, PracticeScreen)
        await pilot.click("#next")
        await wait_for_screen(pilot, ConfirmScreen)
        await pilot.click("#confirm-yes")
        await wait_for_screen(pilot, TaskScreen)
        first_env = app.screen.env
        await simulate(pilot)
        app.screen.query_one("#allele-num_legs", Select).value = 6
        await wait_for(pilot, lambda: app.screen.design.num_legs == 6)
        await simulate(pilot)
        app.screen.query_one("#allele-body_scale-x", AlleleSlider).value = 130
        await wait_for(pilot, lambda: app.screen.design.body_scale[0] == 1.3)
        edited = app.screen.design
        await pilot.press("ctrl+q")  # quits at once: the pending edit is saved first
    assert session._lock_fd is None  # the app closed (and unlocked) the session

    again = StudySession.open(config, "P03")
    assert again.stage is Stage.TASK and again.current_environment == first_env
    assert again.remaining_simulations == 2 and again.current_design == edited
    app = make_app(config, runner, session=again)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, TaskScreen) and screen.env == first_env
        assert "2 of 4 left" in str(screen.query_one("#budget", Static).render())
        assert screen.design == edited and get_allele(screen.design, "num_legs") == 6
        # The design on screen was edited after Simulation 2: no fitness beside it (Simulation 2's is in the list).
        assert str(screen.query_one("#last-result", Static).render()) == NOT_SIMULATED_TEXT
        assert any(str(prompt).startswith("Sim 2: f = ") for prompt, _ in screen.query_one("#load", Select)._options)
        assert ("w", "Walk again") not in footer_keys(screen)  # the walk's frames are not kept over a reconnect
        assert app.resumed
        await pilot.press("ctrl+q")


@pytest.mark.slow
async def test_keyboard_and_mouse_edit_the_design(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    session = StudySession.open(config, "P04")
    session.accept_consent()
    session.finish_tutorial()
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(100, 32)) as pilot:
        screen = app.screen
        assert isinstance(screen, PracticeScreen)
        slider = screen.query_one("#allele-body_scale-y", AlleleSlider)
        slider.focus()
        await pilot.press("right", "right", "shift+right")
        await wait_for(pilot, lambda: screen.design.body_scale[1] == 1.12)
        assert str(screen.query_one("#allele-body_scale-y-value", Static).render()) == "1.12"
        await pilot.click("#allele-body_scale-z", offset=(0, 0))  # the slider's left end
        await wait_for(pilot, lambda: screen.design.body_scale[2] == 0.5)
        shape = screen.query_one("#allele-body_shape", Select)
        shape.focus()
        await pilot.press("enter", "down", "enter")
        await wait_for(pilot, lambda: screen.design.body_shape == 5)
        legs = screen.query_one("#allele-num_legs", Select)
        legs.focus()
        await pilot.press("enter", "up", "up", "enter")  # 4 -> 2 legs: the leg groups are rebuilt
        await wait_for(pilot, lambda: screen.design.num_legs == 2 and len(screen.query("Collapsible")) == 2)
        await pilot.pause(0.6)  # the edit log's debounce
        await simulate(pilot)
    record = session.history("practice")[0]
    assert record.design.body_scale == (1.0, 1.12, 0.5) and record.design.body_shape == 5
    assert record.design.num_legs == 2


@pytest.mark.slow
async def test_walk_is_played_after_the_record_is_saved(tmp_path, runner, small_config):
    config = small_config(tmp_path, simulation_duration_s=1.0)
    session = StudySession.open(config, "P05")
    session.accept_consent()
    session.finish_tutorial()
    renderer = PreviewRenderer()
    app = make_app(config, runner, session=session, renderer=renderer)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            view = app.screen.query_one(RobotView)
            image = view.query_one("#robot-image")  # a CellPicture
            await wait_for(pilot, lambda: image.picture is not None)  # the preview arrived
            assert ("w", "Walk again") not in footer_keys(app.screen)  # no walk yet: no key for it
            await simulate(pilot)
            assert len(session.history("practice")) == 1  # saved before the walk is drawn
            await wait_for(pilot, lambda: view.playing)
            first = image.picture
            await wait_for(pilot, lambda: image.picture is not first, timeout_s=5)  # frames are swapped
            await wait_for(pilot, lambda: ("w", "Walk again") in footer_keys(app.screen))
            await wait_for(pilot, lambda: not view.playing)  # while it plays the running fitness is the only one
            # The panel says it once the screen has the view's WalkPlaying message (soon after, not at once).
            await wait_for(pilot, lambda: "f = " in str(app.screen.query_one("#last-result", Static).render()),
                           timeout_s=5)
    finally:
        renderer.close()


@pytest.mark.slow
async def test_minimum_gap_between_simulations_is_counted_down(tmp_path, runner, small_config):
    config = small_config(tmp_path, min_seconds_between_simulations=4.0)
    session = StudySession.open(config, "P06")
    session.accept_consent()
    session.finish_tutorial()
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(80, 24), notifications=True) as pilot:
        screen = app.screen
        await simulate(pilot)
        await pilot.pause(0.6)  # the countdown ticks every 0.5 s
        button = screen.query_one("#simulate", Button)
        assert re.fullmatch(r"Simulate in [1-4] s", str(button.label)) and button.disabled
        below = [screen.query_one(part).region.y for part in ("#last-result", "#load", "#next")]
        await pilot.press("s")  # refused while counting down, each time with one notice (updated), not a stack
        await pilot.pause(1.1)
        await pilot.press("s", "s")
        await pilot.pause()
        waits = [n for n in app._notifications if n.message.startswith("Please wait")]
        assert len(waits) == 1 and waits[0].message.endswith("s before the next simulation.")
        await wait_for(pilot, lambda: len(screen.query("Toast")) > 0)
        await pilot.pause(0.2)
        shown = [toast._notification.message for toast in screen.query("Toast")]
        assert len([m for m in shown if m.startswith("Please wait")]) == 1, shown
        assert len(session.history("practice")) == 1
        await wait_for(pilot, lambda: not screen.query_one("#simulate", Button).disabled, timeout_s=20)
        assert str(button.label) == "Simulate"
        # the count ended without moving what is under the button (a line of its own came and went)
        assert [screen.query_one(part).region.y for part in ("#last-result", "#load", "#next")] == below
        await simulate(pilot)
    first, second = session.history("practice")
    assert iso_to_epoch(second.started_at) - iso_to_epoch(first.finished_at) >= 4.0


@pytest.mark.slow
async def test_practice_time_limit_moves_on_to_the_task(tmp_path, runner, small_config):
    # The clock as shown (a limit no loaded machine runs out while the test looks) ...
    shown = small_config(tmp_path / "shown", practice_time_limit_s=600.0)
    with StudySession.open(shown, "P07") as session:
        session.accept_consent()
        session.finish_tutorial()
        async with make_app(shown, runner, session=session).run_test(size=(80, 24)) as pilot:
            await wait_for_screen(pilot, PracticeScreen)
            budget = str(pilot.app.screen.query_one("#budget", Static).render())
            assert "time left 10 min" in budget
    # ... and a limit that runs out: the task starts by itself.
    config = small_config(tmp_path, practice_time_limit_s=1.0)
    session = StudySession.open(config, "P07")
    session.accept_consent()
    session.finish_tutorial()
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, TaskScreen), 30)
        assert session.stage is Stage.TASK
        await pilot.press("ctrl+q")


@pytest.mark.slow
async def test_back_after_the_practice_time_ran_out_goes_to_the_task(tmp_path, runner, small_config):
    config = small_config(tmp_path, practice_time_limit_s=0.2)
    session = StudySession.open(config, "P08")
    session.accept_consent()
    session.finish_tutorial()
    await asyncio.sleep(0.3)
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        assert isinstance(app.screen, TaskScreen)
        await pilot.pause(0.2)
        await pilot.press("ctrl+q")
    events, _ = read_events(session.log_path)
    assert [e["event"] for e in events].count("practice_end") == 1


# ---------------------------------------------------------------- replay


@pytest.mark.slow
async def test_replay_of_demo_writes_what_the_headless_driver_writes(tmp_path, runner):
    script = load_replay_script(DEMO_SCRIPT)
    config = load_config(overrides={"data_dir": tmp_path / "app", "simulation_duration_s": SIM_SECONDS})
    report = await replay_in_app(script, config, runner=runner, renderer=PreviewRenderer(enabled=False))
    headless = run_replay_headless(
        script, load_config(overrides={"data_dir": tmp_path / "headless", "simulation_duration_s": SIM_SECONDS})
    )
    assert report.fitness == headless.fitness and set(report.fitness) == {"practice", "ground", "sine", "valley"}
    assert report.simulations == sum(script.simulations(env) for env in ("practice", "ground", "sine", "valley"))

    def simulations(folder: Path) -> list[tuple]:
        events, warnings = read_events(folder / "participants" / "demo" / "events.jsonl")
        assert warnings == []
        return [(e["environment"], e["version"], json.dumps(e["design"]), e["genome"], e["result"]["fitness"])
                for e in events if e["event"] == "simulation"]

    assert simulations(tmp_path / "app") == simulations(tmp_path / "headless")
    events, _ = read_events(tmp_path / "app" / "participants" / "demo" / "events.jsonl")
    start = events[1]  # after the consent
    assert start["event"] == "session_start" and start["synthetic"] is True
    assert [e["event"] for e in events][-2:] == ["session_end", "session_close"]


@pytest.mark.slow
def test_replay_killed_mid_environment_resumes_with_nothing_lost(tmp_path, short_replay_script):
    """kill -9 the replay app between two simulations, run it again: the log ends as one uninterrupted run's."""
    import os
    import signal
    import subprocess
    import sys
    import time

    config_file = tmp_path / "short.toml"
    config_file.write_text(f"simulation_duration_s = {SIM_SECONDS}\n")
    script = short_replay_script("killed")  # 1 simulation in the practice, then 3 in Ground
    command = [sys.executable, "-m", "evorobogami.cli", "replay", str(script), "--data", str(tmp_path / "app"),
               "--config", str(config_file), "--no-preview"]
    log = tmp_path / "app" / "participants" / "killed" / "events.jsonl"
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if log.exists() and log.read_text().count('"event": "simulation"') >= 2:  # Ground's first saved
                break
            time.sleep(0.05)
        os.kill(process.pid, signal.SIGKILL)
    finally:
        process.wait()
    kinds = [e["event"] for e in read_events(log)[0]]
    assert "session_end" not in kinds and kinds.count("simulation") in (2, 3)  # mid-Ground
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "resumed" in done.stdout

    headless = tmp_path / "headless"
    run_replay_headless(load_replay_script(script),
                        load_config(overrides={"data_dir": headless, "simulation_duration_s": SIM_SECONDS}))

    def simulations(path: Path) -> list[tuple]:
        events, _ = read_events(path)
        return [(e["environment"], e["version"], e["genome"], e["result"]["fitness"])
                for e in events if e["event"] == "simulation"]

    assert simulations(log) == simulations(headless / "participants" / "killed" / "events.jsonl")


# ---------------------------------------------------------------- CLI


def run_cli(*argv: str) -> int:
    from evorobogami.cli import main

    return main(list(argv))


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert run_cli("replay", str(tmp_path / "missing.json"), "--data", str(tmp_path)) == 2
    assert "cannot read replay script" in capsys.readouterr().err
    assert run_cli("study", "--participant", "../x", "--data", str(tmp_path)) == 2
    err = capsys.readouterr().err
    assert "only ASCII letters, digits" in err and err.count("\n") == 1
    bad = tmp_path / "bad.toml"
    bad.write_text("simulations_per_environment = 0\n")
    assert run_cli("study", "--config", str(bad), "--participant", "P01") == 2
    assert "simulations_per_environment" in capsys.readouterr().err
    assert run_cli("study", "--data", str(tmp_path), "--participant", "P01") == 2  # pytest's stdin is no terminal
    assert "needs a terminal" in capsys.readouterr().err


@pytest.mark.slow
def test_concurrent_replays_of_two_participants_keep_separate_whole_logs(tmp_path, short_replay_script):
    """Two `evorobogami replay` processes at once on one data folder, as two SSH participants would be."""
    import subprocess
    import sys

    config_file = tmp_path / "short.toml"
    config_file.write_text(f"simulation_duration_s = {SIM_SECONDS}\n")
    scripts = {name: short_replay_script(name) for name in ("p-a", "p-b")}
    processes = {
        name: subprocess.Popen(
            [sys.executable, "-m", "evorobogami.cli", "replay", str(script), "--data", str(tmp_path / "app"),
             "--config", str(config_file), "--no-preview"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for name, script in scripts.items()
    }
    try:
        for name, process in processes.items():
            _, stderr = process.communicate(timeout=600)
            assert process.returncode == 0, f"{name}: {stderr}"
    finally:
        for process in processes.values():  # a failed run leaves nothing behind
            if process.poll() is None:
                process.kill()
                process.communicate()

    for name, script in scripts.items():
        events, warnings = read_events(tmp_path / "app" / "participants" / name / "events.jsonl")
        assert warnings == []
        assert {e["participant"] for e in events if e["event"] == "session_start"} == {name}
        assert [e["event"] for e in events][-2:] == ["session_end", "session_close"]
        headless = tmp_path / f"headless-{name}"
        run_replay_headless(load_replay_script(script),
                            load_config(overrides={"data_dir": headless, "simulation_duration_s": SIM_SECONDS}))
        expected, _ = read_events(headless / "participants" / name / "events.jsonl")

        def simulations(log: list[dict]) -> list[tuple]:
            return [(e["environment"], e["version"], e["genome"], e["result"]["fitness"])
                    for e in log if e["event"] == "simulation"]

        assert simulations(events) == simulations(expected)


@pytest.mark.slow
async def test_last_environment_budget_spent_no_countdown_and_the_footer_says_finish(tmp_path, runner, small_config):
    from textual.widgets._footer import FooterKey

    config = small_config(tmp_path, min_seconds_between_simulations=30, simulations_per_environment=1)
    session = StudySession.open(config, "P09")
    session.accept_consent()
    session.finish_tutorial()
    session.finish_practice()
    session.next_environment()
    session.next_environment()
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = app.screen
        assert isinstance(screen, TaskScreen)
        footer = [str(key.description) for key in screen.query(FooterKey)]
        assert "Finish the study" in footer and "Next environment" not in footer
        assert str(screen.query_one("#next", Button).label) == "Finish the study"
        await simulate(pilot)
        await pilot.pause(0.6)  # a status tick
        assert "Budget spent" in str(screen.query_one("#budget", Static).render())
        assert str(screen.query_one("#simulate", Button).label) == "Simulate"  # no count to one that cannot come
        await pilot.press("n")  # budget spent: no dialog
        await wait_for_screen(pilot, FinishScreen)


@pytest.mark.slow
async def test_leaving_an_environment_early_asks_with_no_focused_and_says_the_keys(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    session = StudySession.open(config, "P33")
    session.accept_consent()
    session.finish_tutorial()
    session.finish_practice()
    first_env = session.current_environment
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for_screen(pilot, TaskScreen)
        await pilot.press("n")  # budget left: asked, and the question cannot be undone
        await wait_for_screen(pilot, ConfirmScreen)
        dialog = app.screen
        assert "cannot come back" in str(dialog.query_one("#confirm-question", Static).render())
        assert dialog.focused is dialog.query_one("#confirm-no", Button)
        assert "y: yes · n or Esc: no" in str(dialog.query_one("#confirm-keys", Static).render())
        await pilot.press("enter")  # Enter out of habit: No, still here
        await wait_for_screen(pilot, TaskScreen)
        assert session.current_environment == first_env
        await pilot.press("n")
        await wait_for_screen(pilot, ConfirmScreen)
        await pilot.press("y")
        await wait_for(pilot, lambda: session.current_environment != first_env)


@pytest.mark.slow
async def test_at_80x24_the_panel_shows_the_description_and_keeps_its_buttons_in_every_environment(
    tmp_path, runner, small_config
):
    """The description was hidden below 100x30; shown, it must not push "Next environment" off the panel."""
    # The fullest panels: the practice with its clock (3 lines) and a countdown, each task with its budget spent.
    config = small_config(tmp_path, simulations_per_environment=1, practice_time_limit_s=600,
                          min_seconds_between_simulations=3)
    session = StudySession.open(config, "P34")
    session.accept_consent()
    session.finish_tutorial()
    app = make_app(config, runner, session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        for _ in range(1 + len(config.environments)):  # the practice, then each environment with its budget spent
            await wait_for(pilot, lambda: isinstance(app.screen, PracticeScreen | TaskScreen) and app.screen.is_mounted)
            await pilot.pause()
            screen = app.screen
            await simulate(pilot)
            await pilot.pause(0.6)
            panel = screen.query_one("#environment-panel")
            if isinstance(screen, PracticeScreen):
                assert "time left" in str(screen.query_one("#budget", Static).render())
                assert str(screen.query_one("#simulate", Button).label).startswith("Simulate in ")
            description = screen.query_one("#env-description", Static)
            assert description.display and description.region.height >= 1
            assert str(description.render()) == load_environment(screen.env).description
            for part in ("#simulate", "#load", "#next"):
                region = screen.query_one(part).region
                assert region.height == 1 and region.bottom <= panel.region.bottom, f"{part} in {screen.env}"
            await pilot.press("n")
            if isinstance(screen, PracticeScreen):
                await wait_for_screen(pilot, ConfirmScreen)
                await pilot.press("y")
            await wait_for(pilot, lambda s=screen: app.screen is not s)
        assert isinstance(app.screen, FinishScreen)
