"""What the participant reads is true of what is on screen: the fitness beside a design is that design's, one
fitness while a walk plays, "Simulating…" while it runs; the turn keys work wherever they are taught, and the
robot stays turned from one screen to the next.

The real app through Pilot, the real simulator in its worker (0.5 s simulations); pictures off except where a
walk must play.
"""

from __future__ import annotations

import re

import pytest
from pilots import wait_for, wait_for_screen
from textual.widgets import Button, Select, Static
from textual.widgets._select import SelectOverlay

from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.designer import NOT_SIMULATED_TEXT, SIMULATING_TEXT
from evorobogami.tui.screens.practice import PracticeScreen
from evorobogami.tui.screens.tutorial import TutorialScreen
from evorobogami.tui.widgets.allele_controls import AlleleControls, AlleleSlider
from evorobogami.tui.widgets.robot_view import RobotView

SIM_SECONDS = 0.5
# A fitness in any of the app's wordings: "f = +0.079 m" (the panel), "fitness +0.055 m" (under a walk).
FITNESS = re.compile(r"(f = |fitness )[+-]\d")


def make_app(config, runner, session, renderer=None) -> StudyApp:
    return StudyApp(config, runner=runner, renderer=renderer or PreviewRenderer(enabled=False), session=session)


def practice_session(config, participant: str) -> StudySession:
    session = StudySession.open(config, participant)
    session.accept_consent()
    session.finish_tutorial()
    return session


def text_of(screen, selector: str) -> str:
    return str(screen.query_one(selector, Static).render())


def fitnesses_on_screen(screen) -> list[str]:
    """Every fitness the screen shows as text: the panel's result and the line under the picture."""
    return [m for selector in ("#last-result", "#robot-placeholder") for m in FITNESS.findall(text_of(screen, selector))
            if screen.query_one(selector, Static).display]


async def simulate(pilot) -> None:
    app = pilot.app
    before = app.simulations_recorded
    await pilot.press("s")
    await wait_for(pilot, lambda: app.simulations_recorded > before and not app.screen.running)


@pytest.mark.slow
async def test_the_panel_never_shows_a_fitness_for_another_design_than_the_one_on_screen(
    tmp_path, runner, small_config
):
    config = small_config(tmp_path, simulation_duration_s=SIM_SECONDS)
    session = practice_session(config, "P40")
    app = make_app(config, runner, session)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for_screen(pilot, PracticeScreen)
        screen = app.screen
        assert not FITNESS.search(text_of(screen, "#last-result"))  # nothing simulated yet
        await simulate(pilot)
        simulated = screen.design
        assert "f = " in text_of(screen, "#last-result")
        slider = screen.query_one("#allele-body_scale-x", AlleleSlider)
        slider.focus()
        await pilot.press("right")  # an edit: the design on screen was never simulated
        await wait_for(pilot, lambda: screen.design != simulated)
        await pilot.pause()
        shown = text_of(screen, "#last-result")
        assert not FITNESS.search(shown) and "not simulated yet" in shown, shown
        assert shown == NOT_SIMULATED_TEXT
        await pilot.press("left")  # back to the design simulated: its fitness is true again
        await wait_for(pilot, lambda: screen.design == simulated)
        await pilot.pause()
        assert "f = " in text_of(screen, "#last-result")
        await pilot.press("right")
        await wait_for(pilot, lambda: screen.design != simulated)
        await pilot.pause(0.6)  # the edit is logged
        await pilot.press("l", "enter")  # load Simulation 1's design: its fitness comes back with it
        await wait_for(pilot, lambda: screen.design == simulated)
        await pilot.pause()
        assert "Simulation 1" in text_of(screen, "#last-result") and "f = " in text_of(screen, "#last-result")


@pytest.mark.slow
async def test_simulating_is_said_in_words_while_it_runs(tmp_path, runner, small_config):
    config = small_config(tmp_path, simulation_duration_s=SIM_SECONDS)
    session = practice_session(config, "P41")
    app = make_app(config, runner, session)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for_screen(pilot, PracticeScreen)
        screen = app.screen
        button = screen.query_one("#simulate", Button)
        screen.action_simulate()  # what s does; the simulation itself runs in the worker from here on
        assert screen.running
        assert str(button.label) == SIMULATING_TEXT and button.disabled
        await wait_for(pilot, lambda: app.simulations_recorded == 1 and not screen.running)
        await pilot.pause()
        assert str(button.label) == "Simulate" and not button.disabled


@pytest.mark.slow
async def test_one_fitness_is_shown_while_the_walk_plays(tmp_path, runner, small_config):
    config = small_config(tmp_path, simulation_duration_s=3.0)
    session = practice_session(config, "P42")
    renderer = PreviewRenderer()
    app = make_app(config, runner, session, renderer=renderer)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            await wait_for_screen(pilot, PracticeScreen)
            screen = app.screen
            view = screen.query_one(RobotView)
            await simulate(pilot)
            await wait_for(pilot, lambda: view.playing)
            seen = 0
            while view.playing:  # every tick of the walk shows one fitness: the running one under the walk
                found = fitnesses_on_screen(screen)
                assert len(found) == 1, (found, text_of(screen, "#last-result"), text_of(screen, "#robot-placeholder"))
                seen += 1
                await pilot.pause(0.1)
            assert seen > 3
            await pilot.pause()
            assert "f = " in text_of(screen, "#last-result")  # at rest the panel gives the recorded fitness
    finally:
        renderer.close()


@pytest.mark.slow
async def test_the_turn_keys_work_on_the_tutorials_first_page_and_the_view_outlasts_the_screen(
    tmp_path, runner, small_config
):
    config = small_config(tmp_path)
    session = StudySession.open(config, "P43")
    session.accept_consent()
    app = make_app(config, runner, session)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for_screen(pilot, TutorialScreen)
        screen = app.screen
        page = screen.query_one("#guide-text", Static)
        assert "',' and '.' turn it" in str(page.render()) and "'t' from above" in str(page.render())
        assert screen.focused is screen.query_one("#guide-next")  # the focus is on the guide, not the designer
        view = screen.query_one(RobotView)
        await pilot.press("full_stop", "full_stop", "comma")
        assert view.view.turns == 1
        await pilot.press("t")
        assert view.view.from_above
        await pilot.press("t", "n")  # on to the practice: the robot is shown from the side it was turned to
        await wait_for_screen(pilot, PracticeScreen)
        practice_view = app.screen.query_one(RobotView)
        assert (practice_view.view.turns, practice_view.view.from_above) == (1, False)
        app.screen.query_one(AlleleControls).query_one("#allele-body_shape").focus()
        await pilot.press("comma")  # works with the focus in the controls too
        assert practice_view.view.turns == 0


@pytest.mark.slow
async def test_no_hidden_tab_stop_between_the_panel_and_the_first_control(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    session = practice_session(config, "P44")
    app = make_app(config, runner, session)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = app.screen
        screen.query_one("#next", Button).focus()
        await pilot.press("tab")
        assert screen.focused is screen.query_one("#allele-body_shape")


@pytest.mark.slow
async def test_simulate_is_filled_only_while_it_has_the_focus(tmp_path, runner, small_config):
    """A filled Simulate beside a focused row read as a second focus: only the focused button is filled."""
    config = small_config(tmp_path)
    session = practice_session(config, "P46")
    app = make_app(config, runner, session)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = app.screen
        simulate_button = screen.query_one("#simulate", Button)
        simulate_button.focus()
        await pilot.pause()
        focused_background = simulate_button.styles.background
        screen.query_one("#allele-body_shape").focus()
        await pilot.pause()
        assert not simulate_button.has_focus
        assert simulate_button.styles.background != focused_background
        assert simulate_button.styles.background == screen.query_one("#next", Button).styles.background


@pytest.mark.slow
async def test_the_earlier_designs_open_above_the_footer_by_mouse_as_with_l(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    session = practice_session(config, "P47")
    app = make_app(config, runner, session)
    async with app.run_test(size=(80, 24)) as pilot:
        await simulate(pilot)
        await simulate(pilot)
        load = app.screen.query_one("#load", Select)
        overlay = load.query_one(SelectOverlay)
        await pilot.click("#load")
        await wait_for(pilot, lambda: load.expanded)
        await pilot.pause()
        by_mouse = overlay.region
        assert by_mouse.bottom <= app.size.height - 1, "the list covers the footer"
        assert overlay.highlighted == 1  # the first design, not the prompt row
        await pilot.press("escape")
        await pilot.pause()
        assert not load.expanded
        await pilot.press("l")
        await wait_for(pilot, lambda: load.expanded)
        await pilot.pause()
        assert overlay.region == by_mouse


@pytest.mark.slow
async def test_opening_a_leg_row_closes_the_one_open(tmp_path, runner, small_config):
    config = small_config(tmp_path)
    session = practice_session(config, "P45")
    app = make_app(config, runner, session)
    async with app.run_test(size=(100, 30)) as pilot:
        controls = app.screen.query_one(AlleleControls)
        controls.open_leg(0)
        await pilot.pause()
        controls.open_leg(2)
        await pilot.pause()
        open_rows = [c.id for c in controls.query("Collapsible") if not c.collapsed]
        assert open_rows == ["leg-2"]


@pytest.mark.slow
async def test_consent_can_be_declined_and_then_nothing_is_stored(tmp_path, runner, small_config):
    from evorobogami.tui.screens.confirm import ConfirmScreen
    from evorobogami.tui.screens.consent import ConsentScreen

    config = small_config(tmp_path)
    session = StudySession.open(config, "P46")
    app = make_app(config, runner, session)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_for_screen(pilot, ConsentScreen)
        assert not app.anything_stored
        await pilot.press("d")  # I do not agree: asked once more, with "Back to the text" focused
        await wait_for_screen(pilot, ConfirmScreen)
        assert app.screen.focused is app.screen.query_one("#confirm-no")
        await pilot.press("y")
        await wait_for(pilot, lambda: not app.is_running)
    assert not app.anything_stored
    assert not (tmp_path / "participants").exists() and not (tmp_path / "registry.jsonl").exists()
