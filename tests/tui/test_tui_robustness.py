"""What a participant must never see, and connections that end or collide.

Real parts: the Textual app through Pilot, and `evorobogami study` as a real
process on a real pseudo-terminal (python's pty) where the terminal itself
is what is tested: no window size, no input at all, a signal, and a second
connection taking over the first's session.
"""

from __future__ import annotations

import asyncio
import fcntl
import functools
import os
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

from processes import Tmux
from textual.widgets import Input, Static

from evorobogami.study.config import load_config
from evorobogami.study.log import read_events
from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import ERRORS_LOG, QUIT_HINT, STUDY_TITLE, StudyApp
from evorobogami.tui.rendering import PreviewRenderer
from evorobogami.tui.screens.confirm import ConfirmScreen
from evorobogami.tui.screens.consent import ConsentScreen
from evorobogami.tui.screens.notices import SOMETHING_WENT_WRONG, EnlargeScreen, ErrorScreen
from evorobogami.tui.screens.tutorial import TutorialScreen
from evorobogami.tui.screens.welcome import WelcomeScreen
from evorobogami.tui.simulation import SimulationRunner
from evorobogami.tui.terminal import PASTE_IDLE_LIMIT_S


def run_async(test):
    @functools.wraps(test)
    def wrapper(*args, **kwargs):
        return asyncio.run(test(*args, **kwargs))

    return wrapper


def small_config(data_dir: Path):
    return load_config(overrides={
        "data_dir": data_dir, "simulation_duration_s": 0.5, "min_seconds_between_simulations": 0,
        "simulations_per_environment": 2, "practice_time_limit_s": 0,
    })


async def wait_for(pilot, condition, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        await pilot.pause(0.02)


async def wait_for_screen(pilot, screen_class, timeout_s: float = 30.0) -> None:
    """Until a ``screen_class`` screen is on top and mounted (its widgets can be clicked)."""
    app = pilot.app
    await wait_for(pilot, lambda: isinstance(app.screen, screen_class) and app.screen.is_mounted
                   and bool(app.screen.children), timeout_s)
    await pilot.pause()


class BrokenRunner:
    """A simulation service with a bug in it: what an unexpected error inside the app looks like."""

    async def simulate(self, design, env_name, *, duration_s):
        raise RuntimeError("an unexpected bug /secret/path/in/the/message")


# ---------------------------------------------------------------- inside the app (Pilot)


@run_async
async def test_an_unexpected_error_shows_a_short_message_and_logs_the_traceback(tmp_path):
    config = small_config(tmp_path)
    session = StudySession.open(config, "P20")
    session.accept_consent()
    session.finish_tutorial()
    app = StudyApp(config, runner=BrokenRunner(), renderer=PreviewRenderer(enabled=False), session=session)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        await wait_for_screen(pilot, ErrorScreen)
        shown = str(app.screen.query_one("#error-text", Static).render())
        assert shown == SOMETHING_WENT_WRONG
        assert "/" not in shown and "Traceback" not in shown
        await pilot.press("q")
    assert app.failed and app.return_code == 1
    log = (tmp_path / ERRORS_LOG).read_text()
    assert "Traceback" in log and "RuntimeError: an unexpected bug" in log and "participant P20" in log
    kinds = [e["event"] for e in read_events(session.log_path)[0]]
    assert kinds[-1] == "session_close"  # the session was still closed properly


@run_async
async def test_a_small_window_is_asked_to_grow_and_the_study_goes_on(tmp_path):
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


class PtyProcess:
    """``command`` on a fresh pseudo-terminal of ``columns`` x ``rows``; everything it writes is collected."""

    def __init__(self, command: list[str], *, columns: int, rows: int) -> None:
        master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))
        env = dict(os.environ, TERM="xterm-256color")
        env.pop("TEXTUAL_DRIVER", None)
        self.process = subprocess.Popen(command, stdin=slave, stdout=slave, stderr=slave, env=env,
                                        start_new_session=True, close_fds=True)
        os.close(slave)
        self.master = master
        self._chunks: list[bytes] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:
                return
            if not chunk:
                return
            self._chunks.append(chunk)

    @property
    def output(self) -> str:
        return b"".join(self._chunks).decode("utf-8", "replace")

    def wait(self, timeout_s: float) -> int:
        try:
            return self.process.wait(timeout=timeout_s)
        finally:
            self._reader.join(timeout=2)

    def close(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        self._reader.join(timeout=2)
        os.close(self.master)


def wait_until(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_a_paste_start_without_its_end_does_not_take_the_keyboard(tmp_path):
    """A lone ESC [200~ made Textual hold every key back, ctrl+q included, until an end that never came."""
    terminal = PtyProcess(study_command(tmp_path), columns=80, rows=24)
    try:
        wait_until(lambda: "Participant ID" in terminal.output, 60, "the welcome screen")
        os.write(terminal.master, b"\x1b[200~")
        time.sleep(PASTE_IDLE_LIMIT_S + 0.5)
        os.write(terminal.master, b"\x11")  # ctrl+q
        assert terminal.wait(30) == 0
    finally:
        terminal.close()


def test_the_terminal_title_is_the_studys_not_the_image_probe(tmp_path):
    """tmux takes textual-image's kitty graphics query (an APC string) as the pane's title."""
    tmux = Tmux(study_command(tmp_path), socket_name=f"evorobogami-title-{os.getpid()}", columns=80, rows=24)
    try:
        wait_until(lambda: "Participant ID" in tmux.screen(), 60, "the welcome screen in tmux")
        assert tmux.show("#{pane_title}") == STUDY_TITLE
    finally:
        tmux.close()


@run_async
async def test_ctrl_c_z_and_backslash_say_how_to_quit(tmp_path):
    app = StudyApp(small_config(tmp_path), runner=None, renderer=PreviewRenderer(enabled=False))  # type: ignore[arg-type]
    async with app.run_test(size=(80, 24), notifications=True) as pilot:
        await pilot.click("#participant-id")  # in the ID field ctrl+c would otherwise be "copy"
        for key in ("ctrl+c", "ctrl+z", "ctrl+backslash"):
            await pilot.press(key)
            await pilot.pause()
            assert app.is_running
        hints = [n.message for n in app._notifications]
        assert hints == [QUIT_HINT]  # one notice, however many keys
    assert "ctrl+q" in QUIT_HINT


def test_a_terminal_with_no_window_size_gets_one_line_and_no_traceback(tmp_path):
    """`ssh -tt` from a non-terminal: a pty of size 0x0 (textual-image's probe divided by it)."""
    terminal = PtyProcess(study_command(tmp_path), columns=0, rows=0)
    try:
        assert terminal.wait(60) == 2
    finally:
        terminal.close()
    out = terminal.output
    assert "no window size" in out and "Traceback" not in out and "ZeroDivisionError" not in out


def test_no_input_prints_no_probe_warning_and_sigterm_saves_and_quits(tmp_path):
    """Under `script` with no input the terminal answers no probe; SIGTERM then ends the app as ctrl+q does."""
    config = small_config(tmp_path)
    with StudySession.open(config, "P22") as session:
        session.accept_consent()
        log = session.log_path
    terminal = PtyProcess(study_command(tmp_path, "--participant", "P22"), columns=80, rows=24)
    try:
        wait_until(lambda: "Tutorial" in terminal.output, 60, "the tutorial on screen")
        terminal.process.send_signal(signal.SIGTERM)
        assert terminal.wait(30) == 0
    finally:
        terminal.close()
    out = terminal.output
    for unwanted in ("Failed to get cell size", "Traceback", "TimeoutError", "Error"):
        assert unwanted not in out
    assert "connect again with the same participant ID to continue" in out
    kinds = [e["event"] for e in read_events(log)[0]]
    assert kinds[-2:] == ["session_start", "session_close"]


@run_async
async def test_the_same_id_in_a_second_connection_takes_over_the_first(tmp_path):
    config = small_config(tmp_path)
    with StudySession.open(config, "P07") as session:
        session.accept_consent()
        log = session.log_path
    first = PtyProcess(study_command(tmp_path, "--participant", "P07"), columns=80, rows=24)
    try:
        wait_until(lambda: "Tutorial" in first.output, 60, "the first connection's tutorial")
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
    assert "connect again with the same participant ID" in first.output
