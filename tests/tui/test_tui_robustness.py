"""What a participant must never see, and connections that end or collide.

Real parts: the Textual app through Pilot, and `evorobogami study` as a real
process on a real pseudo-terminal (python's pty) where the terminal itself
is what is tested: no window size, no input at all, a signal, and a second
connection taking over the first's session.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest
from pilots import wait_for, wait_for_screen
from processes import PtyProcess, Tmux, wait_until
from textual.widgets import Input, Static

from evorobogami.study.log import read_events
from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import ERRORS_LOG, QUIT_HINT, QUIT_HINT_BEFORE_CONSENT, STUDY_TITLE, StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.screens.consent import ConsentScreen
from evorobogami.tui.screens.notices import SOMETHING_WENT_WRONG, EnlargeScreen, ErrorScreen
from evorobogami.tui.screens.tutorial import TutorialScreen
from evorobogami.tui.screens.welcome import WelcomeScreen
from evorobogami.tui.simulation import SimulationRunner
from evorobogami.tui.terminal import PASTE_IDLE_LIMIT_S


class BrokenRunner:
    """A simulation service with a bug in it: what an unexpected error inside the app looks like."""

    async def simulate(self, design, env, *, duration_s):
        raise RuntimeError("an unexpected bug /secret/path/in/the/message")


# ---------------------------------------------------------------- inside the app (Pilot)


class BrokenPictures(PreviewRenderer):
    """Pictures with a bug in them: an unexpected error inside the robot view's drawing worker."""

    def __init__(self) -> None:
        super().__init__(enabled=True, graphics_protocol=False)

    async def preview(self, design, env, **_drawing):
        raise RuntimeError("an unexpected bug /secret/path/in/the/picture")


@pytest.mark.slow
@pytest.mark.parametrize("broken", ["simulation", "picture"])
async def test_an_unexpected_error_shows_a_short_message_and_logs_the_traceback(tmp_path, small_config, broken):
    """A bug in the app's simulation worker or in the robot view's drawing worker: the same one error path."""
    config = small_config(tmp_path)
    session = StudySession.open(config, "P20")
    session.accept_consent()
    session.finish_tutorial()
    renderer = BrokenPictures() if broken == "picture" else PreviewRenderer(enabled=False)
    app = StudyApp(config, runner=BrokenRunner(), renderer=renderer, session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        if broken == "simulation":
            await pilot.press("s")
        # else the practice's first preview fails
        await wait_for_screen(pilot, ErrorScreen)
        shown = str(app.screen.query_one("#error-text", Static).render())
        assert shown == SOMETHING_WENT_WRONG
        assert "/" not in shown and "Traceback" not in shown
        await pilot.press("q")
    assert app.failed and app.return_code == 1
    log = (tmp_path / ERRORS_LOG).read_text()
    assert "Traceback" in log and "RuntimeError: an unexpected bug" in log and "participant P20" in log
    assert ("_draw_preview" in log) == (broken == "picture")
    kinds = [e["event"] for e in read_events(session.log_path)[0]]
    assert kinds[-1] == "session_close"  # the session was still closed properly


async def test_a_small_window_is_asked_to_grow_and_the_study_goes_on(tmp_path, small_config):
    config = small_config(tmp_path)
    with SimulationRunner() as runner:
        app = StudyApp(config, runner=runner, renderer=PreviewRenderer(enabled=False))
        async with app.run_test(size=(70, 20)) as pilot:
            await wait_for_screen(pilot, EnlargeScreen)
            text = str(app.screen.query_one("#enlarge-text", Static).render())
            assert "please enlarge the window to at least 80x24" in text.lower() and "70x20" in text
            await pilot.resize_terminal(79, 30)  # still too narrow
            await pilot.pause(0.1)
            assert isinstance(app.screen, EnlargeScreen)
            assert "79x30" in str(app.screen.query_one("#enlarge-text", Static).render())
            await pilot.resize_terminal(80, 24)
            await wait_for_screen(pilot, WelcomeScreen)
            app.screen.query_one("#participant-id", Input).value = "P21"
            app.screen.query_one("#participant-id", Input).focus()
            await pilot.press("enter")
            await wait_for_screen(pilot, ConsentScreen)
            await pilot.resize_terminal(60, 24)  # shrunk again: the notice stays in front of the next screen
            await wait_for_screen(pilot, EnlargeScreen)
            await pilot.resize_terminal(100, 30)
            await wait_for_screen(pilot, ConsentScreen)


# ---------------------------------------------------------------- a real process on a real terminal


def study_command(data: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "evorobogami.cli", "study", "--data", str(data), "--no-preview", *extra]


def on_a_terminal(command: list[str], *, columns: int = 80, rows: int = 24) -> PtyProcess:
    """``command`` on a fresh xterm-256color pty (Textual's own driver, whatever the environment names)."""
    env = dict(os.environ, TERM="xterm-256color")
    env.pop("TEXTUAL_DRIVER", None)
    return PtyProcess(command, env=env, columns=columns, rows=rows)


@pytest.mark.slow
def test_a_paste_start_without_its_end_does_not_take_the_keyboard(tmp_path):
    """A lone ESC [200~ made Textual hold every key back, ctrl+q included, until an end that never came."""
    terminal = on_a_terminal(study_command(tmp_path))
    try:
        wait_until(lambda: "Participant ID" in terminal.text, 60, "the welcome screen")
        terminal.write(b"\x1b[200~")
        time.sleep(PASTE_IDLE_LIMIT_S + 0.5)
        terminal.write(b"\x11")  # ctrl+q
        assert terminal.wait(30) == 0
    finally:
        terminal.close()


@pytest.mark.slow
def test_the_terminal_title_is_the_studys_not_the_image_probe(tmp_path):
    """tmux takes textual-image's kitty graphics query (an APC string) as the pane's title."""
    tmux = Tmux(study_command(tmp_path), socket_name=f"evorobogami-title-{os.getpid()}", columns=80, rows=24)
    try:
        wait_until(lambda: "Participant ID" in tmux.screen(), 60, "the welcome screen in tmux")
        assert tmux.show("#{pane_title}") == STUDY_TITLE
    finally:
        tmux.close()


async def test_ctrl_c_z_and_backslash_say_how_to_quit(tmp_path, small_config):
    app = StudyApp(small_config(tmp_path), runner=None, renderer=PreviewRenderer(enabled=False))  # type: ignore[arg-type]
    async with app.run_test(size=(80, 24), notifications=True) as pilot:
        await pilot.click("#participant-id")  # in the ID field ctrl+c would otherwise be "copy"
        for key in ("ctrl+c", "ctrl+z", "ctrl+backslash"):
            await pilot.press(key)
            await pilot.pause()
            assert app.is_running
        hints = [n.message for n in app._notifications]
        # One notice, however many keys; before consent it says nothing is stored, not that designs are saved.
        assert hints == [QUIT_HINT_BEFORE_CONSENT]
    assert "ctrl+q" in QUIT_HINT and "ctrl+q" in QUIT_HINT_BEFORE_CONSENT and "saved" not in QUIT_HINT_BEFORE_CONSENT


def test_a_terminal_with_no_window_size_gets_one_line_and_no_traceback(tmp_path):
    """`ssh -tt` from a non-terminal: a pty of size 0x0 (textual-image's probe divided by it)."""
    terminal = on_a_terminal(study_command(tmp_path), columns=0, rows=0)
    try:
        assert terminal.wait(60) == 2
    finally:
        terminal.close()
    out = terminal.text
    assert "no window size" in out and "Traceback" not in out and "ZeroDivisionError" not in out


@pytest.mark.slow
def test_no_input_prints_no_probe_warning_and_sigterm_saves_and_quits(tmp_path, small_config):
    """Under `script` with no input the terminal answers no probe; SIGTERM then ends the app as ctrl+q does."""
    config = small_config(tmp_path)
    with StudySession.open(config, "P22") as session:
        session.accept_consent()
        log = session.log_path
    terminal = on_a_terminal(study_command(tmp_path, "--participant", "P22"))
    try:
        wait_until(lambda: "Tutorial" in terminal.text, 60, "the tutorial on screen")
        terminal.process.send_signal(signal.SIGTERM)
        assert terminal.wait(30) == 0
    finally:
        terminal.close()
    out = terminal.text
    for unwanted in ("Failed to get cell size", "Traceback", "TimeoutError", "Error"):
        assert unwanted not in out
    assert "connect again with the same participant ID to continue" in out
    kinds = [e["event"] for e in read_events(log)[0]]
    assert kinds[-2:] == ["session_start", "session_close"]


@pytest.mark.slow
async def test_the_same_id_in_a_second_connection_takes_over_the_first(tmp_path, small_config):
    config = small_config(tmp_path)
    with StudySession.open(config, "P07") as session:
        session.accept_consent()
        log = session.log_path
    first = on_a_terminal(study_command(tmp_path, "--participant", "P07"))
    try:
        wait_until(lambda: "Tutorial" in first.text, 60, "the first connection's tutorial")
        with SimulationRunner() as runner:
            app = StudyApp(config, runner=runner, renderer=PreviewRenderer(enabled=False))
            async with app.run_test(size=(80, 24)) as pilot:
                app.screen.query_one("#participant-id", Input).value = "P07"
                app.screen.query_one("#participant-id", Input).focus()
                await pilot.press("enter")
                await wait_for_screen(pilot, ConfirmScreen)
                question = str(app.screen.query_one("#confirm-question", Static).render())
                assert question.startswith("P07 is open in another connection since ")
                assert question.endswith("Take over? The other connection will be closed.")
                await pilot.press("y")
                await wait_for(pilot, lambda: app.session is not None, timeout_s=30)
                await wait_for_screen(pilot, TutorialScreen)
                assert app.resumed
                assert first.wait(10) == 0  # the first connection saved and ended cleanly
                await pilot.press("ctrl+q")
    finally:
        first.close()
    events = read_events(log)[0]
    kinds = [e["event"] for e in events]
    # first connection: start, close; this one: start, close
    assert kinds[-4:] == ["session_start", "session_close", "session_start", "session_close"]
    assert "connect again with the same participant ID" in first.text
