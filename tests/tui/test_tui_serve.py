"""`evorobogami serve` as an online study: a real server process on a loopback port, driven over HTTP and its
WebSocket as textual-serve's page drives it (aiohttp's client; tests/e2e/test_browser.py drives a real Chromium).

What is checked: the page's title and its safe defaults (no folder listing, nothing from another site, the
WebSocket's Origin, no client address or browser in the log), the study links (an altered or missing link
opens nothing, a typed ID is never asked for, a finished participant gets their completion code and no app),
the waiting room (a place and an estimate at once, let in when a place frees), the same link opened again, and
the end message of each way a session ends.
"""

from __future__ import annotations

import asyncio
import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import aiohttp
import pytest
from processes import ROOT, describe, end_within, free_port, kill_all

from evorobogami.sim.simulation import simulate
from evorobogami.study.config import load_config
from evorobogami.study.log import utc_now_iso
from evorobogami.study.protocol import StudySession
from evorobogami.tui.app import STUDY_TITLE

pytestmark = pytest.mark.slow

CODE = "C0DE4242"
STUDY = f"""\
participant_id_from = "signed_link"
max_participants_at_once = 1
completion_code = "{CODE}"
environments = ["ground"]
simulations_per_environment = 1
practice_enabled = false
simulation_duration_s = 0.5
min_seconds_between_simulations = 0
"""
ESCAPE = re.compile(r"\x1b(\[[0-9;?<>=]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)|[PX^_][^\x1b]*\x1b\\|[ -/]*[0-~])")
APP_START_S = 120  # an app's first screen on a loaded 2-core machine


@dataclass
class Server:
    port: int
    process: subprocess.Popen
    config: Path
    data: Path
    log: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def link(self, participant: str) -> str:
        out = subprocess.run([sys.executable, "-m", "evorobogami.cli", "links", "--config", str(self.config),
                              "--data", str(self.data), "--url", f"{self.url}/", participant],
                             check=True, capture_output=True, text=True, cwd=ROOT).stdout
        return out.splitlines()[1].split(",", 1)[1]


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    config = tmp_path / "study.toml"
    config.write_text(STUDY)
    data = tmp_path / "data"
    log = tmp_path / "serve.log"
    port = free_port()
    with log.open("w") as out:
        process = subprocess.Popen([sys.executable, "-m", "evorobogami.cli", "serve", "--port", str(port),
                                    "--config", str(config), "--data", str(data), "--no-preview"],
                                   stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    served = Server(port, process, config, data, log)
    import psutil

    try:
        deadline = time.monotonic() + 60
        while "listening" not in log.read_text():
            assert process.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        time.sleep(0.3)
        yield served
    finally:
        apps = psutil.Process(process.pid).children(recursive=True) if process.poll() is None else []
        process.terminate()
        process.wait(timeout=60)
        survivors = end_within(apps, 20)
        seen = describe(survivors)
        kill_all(survivors)
        assert not survivors, f"left behind by the server's apps:\n{seen}"


@dataclass
class Tab:
    """One browser tab's WebSocket: the terminal text it was sent and the end message, read in the background."""

    ws: aiohttp.ClientWebSocketResponse
    text: str = ""
    raw: bytes = b""  # the terminal's bytes as sent, escape sequences included
    end: str | None = None
    closed: asyncio.Event = field(default_factory=asyncio.Event)
    task: asyncio.Task | None = None

    async def read(self) -> None:
        async for message in self.ws:
            if message.type == aiohttp.WSMsgType.BINARY:
                self.raw += message.data
                self.text += ESCAPE.sub("", message.data.decode("utf-8", "replace"))
            elif message.type == aiohttp.WSMsgType.TEXT:
                kind, data = json.loads(message.data)[:2]
                if kind == "evorobogami_end":
                    self.end = data["message"]
        self.closed.set()

    async def shows(self, words: str, timeout_s: float) -> float:
        started = time.monotonic()
        while words not in self.text:
            assert not self.closed.is_set(), f"closed before '{words}' was drawn: {self.text[-500:]!r} {self.end}"
            assert time.monotonic() - started < timeout_s, f"'{words}' not drawn: {self.text[-500:]!r}"
            await asyncio.sleep(0.05)
        return time.monotonic() - started


async def open_tab(session: aiohttp.ClientSession, server: Server, link: str) -> Tab:
    async with session.get(link) as response:
        assert response.status == 200, await response.text()
        page = await response.text()
    ws_url = re.search(r'data-session-websocket-url="([^"]+)"', page).group(1)  # type: ignore[union-attr]
    ws = await session.ws_connect(f"{ws_url}?width=100&height=30", headers={"Origin": server.url})
    tab = Tab(ws)
    tab.task = asyncio.create_task(tab.read())
    return tab


async def test_the_page_is_safe_and_a_link_opens_only_its_participant(server: Server):
    link = server.link("P01")
    async with aiohttp.ClientSession() as session:
        async with session.get(link) as response:
            page = await response.text()
            assert response.status == 200
            assert response.headers["Referrer-Policy"] == "no-referrer"
        assert f"<title>{STUDY_TITLE}</title>" in page
        assert "googleapis" not in page and not re.search(r"""(src|href)=["']https?://(?!127\.0\.0\.1)""", page)
        async with session.get(f"{server.url}/static/") as response:
            assert response.status in (403, 404)  # no folder listing
        async with session.get(f"{server.url}/static/fonts/RobotoMono-VariableFont_wght.ttf") as response:
            assert response.status == 200  # the page's font is served here
        # No link, an altered one, a typed ID: a page that says so, and no app.
        for bad, words in [(server.url + "/", "personal link"), (link.replace("P01", "P02"), "not valid"),
                           (f"{server.url}/?participant=P01", "not valid")]:
            async with session.get(bad) as response:
                assert response.status == 403
                assert words in await response.text()
        ws_url = re.search(r'data-session-websocket-url="([^"]+)"', page).group(1)  # type: ignore[union-attr]
        # Another site, none, and another site whose name points here (DNS rebinding: its Host is its own).
        rebound = f"evil.example:{server.port}"
        for headers in ({"Origin": "https://evil.example"}, {}, {"Origin": f"http://{rebound}", "Host": rebound}):
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await session.ws_connect(f"{ws_url}?width=80&height=24", headers=headers)
            assert refused.value.status == 403
        # The page's ticket (the refused sockets did not use it) opens one socket, once.
        ws = await session.ws_connect(f"{ws_url}?width=80&height=24", headers={"Origin": server.url})
        tab = Tab(ws)
        tab.task = asyncio.create_task(tab.read())
        await tab.shows("Starting the study", 5)
        await tab.ws.close()
        with pytest.raises(aiohttp.WSServerHandshakeError):
            await session.ws_connect(f"{ws_url}?width=80&height=24", headers={"Origin": server.url})
    # A finished participant's link: the completion code, no app.
    config = load_config(server.config, overrides={"data_dir": server.data})
    done = StudySession.open(config, "P09")
    done.accept_consent()
    done.finish_tutorial()
    started = utc_now_iso()
    result = simulate(done.current_design, done.current_environment, duration_s=0.2)
    done.record_simulation(done.current_design, result.summary(), started, utc_now_iso())
    done.next_environment()
    done.close()
    async with aiohttp.ClientSession() as session, session.get(server.link("P09")) as response:
        page = await response.text()
        assert response.status == 200 and CODE in page and "data-session-websocket-url" not in page
        assert str(server.data) not in page
    log = server.log.read_text()
    lines = [line for line in log.splitlines() if not line.startswith("serve: listening")]
    assert not [line for line in lines if "127.0.0.1" in line or "Python" in line or "aiohttp" in line], log


async def test_waiting_room_same_link_again_and_each_end_says_what_to_do(server: Server):
    first, second = server.link("P01"), server.link("P02")
    async with aiohttp.ClientSession() as session:
        a = await open_tab(session, server, first)
        await a.shows("I agree", APP_START_S)  # the app's consent screen
        # The app's first output switches the page to the blank alternate screen, seconds before its first
        # screen: "Starting the study" is drawn there too, so the words stay until the consent screen.
        before, switch, after = a.raw.partition(b"\x1b[?1049h")
        assert switch and b"Starting the study" in before
        assert 0 <= after.find(b"Starting the study") < after.find(b"I agree")
        b = await open_tab(session, server, second)
        assert await b.shows("number 1 in the queue", 1.0) < 1.0
        assert "Your turn comes in about" in b.text
        # The same link in a new tab: the old one is told and closed, the new one takes its place.
        a2 = await open_tab(session, server, first)
        await asyncio.wait_for(a.closed.wait(), 30)
        assert a.end is not None and "opened in another tab" in a.end
        await a2.shows("I agree", APP_START_S)
        assert "Starting the study" not in b.text.split("number 1 in the queue")[-1]  # still waiting
        # ctrl+q in the app: saved, and the place goes to the next in the queue.
        await a2.ws.send_json(["stdin", "\x11"])
        await asyncio.wait_for(a2.closed.wait(), 30)
        assert a2.end is not None and "open your study link again" in a2.end
        await b.shows("Starting the study", 30)
        await b.shows("I agree", APP_START_S)
        # The server stops: the tab says so and what to do.
        server.process.send_signal(signal.SIGTERM)
        await asyncio.wait_for(b.closed.wait(), 60)
        assert b.end is not None and "server is restarting" in b.end
    assert server.process.wait(timeout=60) == 0


def test_public_needs_the_address_browsers_open():
    result = subprocess.run([sys.executable, "-m", "evorobogami.cli", "serve", "--host", "0.0.0.0", "--public",
                             "--port", "0"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "--public needs --public-url" in result.stderr
