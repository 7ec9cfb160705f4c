"""The study app's screens for an online study: the welcome screen before anything exists, a finished ID typed
again, and the finish screen's hand-back to the recruitment panel (the completion code, the completion address).

The real app in Pilot, with real simulations; a finished participant is made through study/ (one environment,
one simulation).
"""

from __future__ import annotations

import pytest
from textual.widgets import Button, Static
from textual.widgets._footer import FooterKey

from evorobogami.sim.simulation import simulate
from evorobogami.study.log import utc_now_iso
from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.finish import FinishScreen
from evorobogami.tui.screens.welcome import WelcomeScreen

CODE = "C0DE4242"
URL = "https://app.prolific.com/submissions/complete?cc=C0DE4242"


def finished(config, participant_id: str) -> None:
    session = StudySession.open(config, participant_id)
    session.accept_consent()
    session.finish_tutorial()
    started = utc_now_iso()
    result = simulate(session.current_design, session.current_environment, duration_s=0.2)
    session.record_simulation(session.current_design, result.summary(), started, utc_now_iso())
    session.next_environment()
    session.close()


def text(screen, selector: str) -> str:
    return str(screen.query_one(selector, Static).render())


@pytest.fixture
def one_step(study_config, tmp_path):
    def make(**changes):
        return study_config(tmp_path / "data", environments=["ground"], simulations_per_environment=1,
                            practice_enabled=False, **changes)

    return make


async def test_the_id_screen_offers_no_save_and_quit_and_a_finished_id_shows_no_path(one_step, runner, tmp_path):
    config = one_step()
    finished(config, "P01")
    app = StudyApp(config, runner=runner, renderer=PreviewRenderer(enabled=False))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        assert isinstance(app.screen, WelcomeScreen)
        assert not [key for key in app.screen.query(FooterKey) if "quit" in str(key.description).lower()]
        await pilot.press(*"P01", "enter")
        await pilot.pause(0.2)
        message = text(app.screen, "#participant-error")
        assert "already complete for P01" in message
        assert str(tmp_path) not in message and "data" not in message


@pytest.mark.parametrize("size", [(80, 24), (100, 30)])
async def test_the_finish_screen_gives_the_completion_code_and_address(one_step, runner, size):
    config = one_step(completion_code=CODE, completion_url=URL)
    session = StudySession.open(config, "P02")
    session.accept_consent()
    session.finish_tutorial()
    app = StudyApp(config, runner=runner, renderer=PreviewRenderer(enabled=False), session=session)
    async with app.run_test(size=size) as pilot:
        await pilot.pause()
        assert not app.query("#finish-code")  # not before the last environment is saved
        await pilot.press("s")
        while app.simulations_recorded == 0:
            await pilot.pause(0.05)
        await pilot.press("n")
        await pilot.pause()
        await pilot.press("y")
        await pilot.pause(0.2)
        assert isinstance(app.screen, FinishScreen)
        assert text(app.screen, "#finish-code") == CODE
        # In a terminal (SSH) the address is shown to open by hand; no browser of ours is opened.
        assert URL in text(app.screen, "#finish-note")
        assert app.screen.query_one(Button).id == "finish-quit"
        app.save_screenshot(f"finish-{size[0]}x{size[1]}.svg", path=str(config.data_dir.parent))
