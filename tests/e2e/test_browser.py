"""Browser mode end to end: `evorobogami serve` (textual-serve) on loopback, Debian's Chromium driven by
Playwright, one participant.

The participant types an ID, clicks "Continue" and "I agree", pages through the
tutorial, clicks Simulate in the practice and sees the fitness, then quits; the
test asserts the fitness text on the page, the simulation's record in the log,
and the page's end message (what to do to continue).

xterm.js draws the terminal on a canvas, so the page's text is read from what
the server sends it: the WebSocket frames are the terminal's byte stream, and
the cursor positions in it (``ESC[row;colH``) say where a label is drawn, which
is where the test clicks. Skipped where Chromium or Playwright is missing
(scripts/test.sh installs Debian's chromium when it runs as root; browser
builds are never downloaded: Playwright uses the system Chromium).
"""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import time
import unicodedata
from collections.abc import Iterator
from pathlib import Path

import pytest
from processes import EVOROBOGAMI, ROOT, describe, end_within, events, free_port, kill_all, kinds, wait_until

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1280, "height": 800}
# The buttons between the ID and the tutorial: the latest drawn is clicked (the ID can have its own screen).
PROCEED_LABELS = ("I agree", "Continue")
STUDY_CONFIG = """\
simulation_duration_s = 1.0
practice_time_limit_s = 0
min_seconds_between_simulations = 0
"""

sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (pip install -e '.[dev]')")
pytestmark = [
    pytest.mark.skipif(not CHROMIUM.exists(), reason="no /usr/bin/chromium (apt-get install chromium)"),
    # One worker runs them one after another (pytest-xdist's --dist loadgroup): each drives a whole Chromium.
    pytest.mark.xdist_group("browser"),
    pytest.mark.slow,
]

CURSOR_MOVE = re.compile(rb"\x1b\[(\d+);(\d+)H")
ESCAPE = re.compile(rb"\x1b(\[[0-9;?<>=]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)|[PX^_][^\x1b]*\x1b\\|[ -/]*[0-~])")


class TerminalStream:
    """The bytes the server sent the page's terminal, and where a text was last drawn in them."""

    def __init__(self) -> None:
        self.data = b""

    def received(self, payload: bytes | str) -> None:
        if isinstance(payload, bytes):  # binary frames are terminal output; text frames are control messages
            self.data += payload

    def text(self) -> str:
        return ESCAPE.sub(b"", self.data).decode("utf-8", "replace")

    def latest(self, labels: tuple[str, ...]) -> str | None:
        """Of ``labels``, the one drawn last (None if none is drawn)."""
        drawn = {label: self.data.rfind(label.encode()) for label in labels}
        best = max(drawn, key=lambda label: drawn[label])
        return best if drawn[best] >= 0 else None

    def position(self, label: str, *, since: int = 0) -> tuple[int, int] | None:
        """(row, column), 1-based, of the latest drawing of ``label`` (after byte ``since``): the cursor move
        before it plus the cells drawn between (Textual moves the cursor to each run of changed cells and
        writes them)."""
        encoded = label.encode()
        end = len(self.data)
        while (start := self.data.rfind(encoded, since, end)) >= 0:
            moves = list(CURSOR_MOVE.finditer(self.data, 0, start))
            if moves:
                move = moves[-1]
                between = ESCAPE.sub(b"", self.data[move.end():start]).decode("utf-8", "replace")
                if "\n" not in between and "\r" not in between:
                    cells = sum(2 if unicodedata.east_asian_width(ch) in "WF" else 1 for ch in between)
                    return int(move.group(1)), int(move.group(2)) + cells
            end = start
        return None


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[int, Path]]:
    """textual-serve running the study app on 127.0.0.1; yields (port, data folder)."""
    config = tmp_path / "study.toml"
    config.write_text(STUDY_CONFIG)
    data = tmp_path / "data"
    port = free_port()
    serve = subprocess.Popen([str(EVOROBOGAMI), "serve", "--host", "127.0.0.1", "--port", str(port),
                              "--config", str(config), "--data", str(data)], cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        def listening() -> bool:
            with socket.socket() as sock:
                return sock.connect_ex(("127.0.0.1", port)) == 0

        wait_until(listening, 30, "textual-serve to listen")
        yield port, data
    finally:
        import psutil

        apps = psutil.Process(serve.pid).children(recursive=True)
        serve.terminate()
        serve.wait(timeout=10)
        survivors = end_within(apps, 10)  # the app ends when its pipes close, its workers with it
        seen = describe(survivors)
        kill_all(survivors)
        assert not survivors, f"left behind by textual-serve's app:\n{seen}"


def test_participant_in_a_browser_reaches_a_practice_fitness(server: tuple[int, Path], tmp_path: Path):
    port, data = server
    started = time.monotonic()

    def mark(step: str) -> None:  # each step's time, shown with -s
        print(f"{time.monotonic() - started:6.1f} s  {step}")

    log = data / "participants" / "P01" / "events.jsonl"
    stream = TerminalStream()
    size: dict[str, int] = {}

    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport=VIEWPORT)

            def watch(ws) -> None:  # the terminal's size is in the WebSocket's URL: /ws?width=W&height=H
                size.update((k, int(v)) for k, v in re.findall(r"(width|height)=(\d+)", ws.url))
                ws.on("framereceived", stream.received)

            page.on("websocket", watch)

            def pause(seconds: float) -> None:  # events (the WebSocket's frames) arrive only inside Playwright calls
                page.wait_for_timeout(seconds * 1000)

            def wait(condition, timeout_s: float, what) -> None:  # type: ignore[no-untyped-def]
                wait_until(condition, timeout_s, what, pause=pause)

            mark("browser up")
            page.goto(f"http://127.0.0.1:{port}/")

            def shot() -> str:
                page.screenshot(path=str(tmp_path / "page.png"))
                return f"screenshot {tmp_path / 'page.png'}; text on the page (last 1500 characters):\n" \
                       f"{stream.text()[-1500:]}"

            def click(label: str, *, since: int = 0) -> None:
                row_column = stream.position(label, since=since)
                assert row_column is not None, f"'{label}' is not drawn on the page; {shot()}"
                row, column = row_column
                box = page.locator(".xterm-screen").bounding_box()
                assert box is not None
                cell_w, cell_h = box["width"] / size["width"], box["height"] / size["height"]
                page.mouse.click(box["x"] + (column - 1 + len(label) / 2) * cell_w, box["y"] + (row - 0.5) * cell_h)

            wait(lambda: "Participant ID" in stream.text(), 90, lambda: f"the welcome screen; {shot()}")
            mark("welcome screen")
            # The page gives the keyboard to the terminal by itself (it stayed on the page's body before), and
            # the app gives the ID field the focus: the participant types at once, with no click.
            wait(lambda: page.evaluate("document.activeElement.className").startswith("xterm-helper-textarea"),
                 10, lambda: f"the terminal's input to have the focus, not "
                             f"{page.evaluate('document.activeElement.tagName')}; {shot()}")
            page.keyboard.type("P01")
            wait(lambda: "P01" in stream.text(), 20, lambda: f"the typed ID on the page; {shot()}")

            def consented() -> bool:  # the ID's "Continue" (if the welcome has one), then "I agree"
                if "consent" not in kinds(log):
                    label = stream.latest(PROCEED_LABELS)
                    if label is not None:
                        click(label)
                    pause(1)
                return "consent" in kinds(log)

            wait(consented, 45, lambda: f"consent in the log; {shot()}")

            mark("consent")
            def practising() -> bool:  # "]" pages the tutorial; on its last page it starts the practice
                if "practice_start" not in kinds(log):
                    page.keyboard.press("BracketRight")
                    pause(0.3)
                return "practice_start" in kinds(log)

            wait(practising, 60, lambda: f"the practice; {shot()}")
            practice_drawn = len(stream.data)  # from here on the page draws the practice's screen
            wait(lambda: stream.position("Simulate", since=practice_drawn) is not None, 30,
                 lambda: f"the practice designer; {shot()}")
            mark("practice designer")
            pause(1)  # let the screen settle before clicking

            def simulated() -> bool:  # the layout may still move after the first drawing: look again, click again
                if "simulation" not in kinds(log):
                    click("Simulate", since=practice_drawn)
                    pause(4)
                return "simulation" in kinds(log)

            wait(simulated, 60, lambda: f"a simulation record in the log; {shot()}")
            mark("simulation recorded")
            record = next(event for event in events(log) if event["event"] == "simulation")
            assert record["environment"] == "practice"
            shown = f"f = {record['result']['fitness']:+.3f} m"
            wait(lambda: shown in stream.text(), 30, lambda: f"'{shown}' on the page; {shot()}")
            mark("fitness on the page")
            # ctrl+q: the page says what happened and what to do, in place of textual-serve's "Session ended".
            page.keyboard.press("Control+q")
            dialog = page.locator(".closed-dialog .message")
            wait(lambda: dialog.is_visible() and "type the same participant ID" in dialog.inner_text(), 30,
                 lambda: f"the end message; {shot()}")
            assert page.locator(".closed-dialog button").inner_text() == "Open the study again"
            mark("end message")
        finally:
            browser.close()


def test_chromium_is_the_system_one():
    # Playwright must never fetch a browser build here: the test launches the system Chromium by path.
    assert shutil.which("chromium") == str(CHROMIUM)
