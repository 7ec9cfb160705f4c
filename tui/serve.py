"""The study app in browsers: textual-serve's page and app processes, with study links, a waiting room and clear ends.

Each admitted browser tab runs its own ``evorobogami study`` process
(textual-serve's ``AppService``). Around it this server adds what an online
study needs (docs/study/online.md):

- the participant ID from the link (``study.online``: signed per-participant
  links or the panel's URL parameter), checked when the page is asked for; the
  page's WebSocket address then carries a one-use ticket for that participant,
  so the ID never travels on its own. Opening the same link again closes the
  older tab (it is told so) and continues in the new one; a finished
  participant gets a page with their completion code, not an app;
- a waiting room: at most ``max_participants_at_once`` apps at once; the others
  see their place and an estimate on the page's terminal at once, and are let in
  in order; a participant who leaves frees the place;
- safe defaults: the WebSocket's Origin must be the study's own address (``--public-url``; on loopback
  without it, loopback's names), the static
  files have no folder listing, the page loads nothing from another site (the
  font comes from textual-serve's own files), no client address or browser is
  logged (aiohttp's access log is off), and the server's heartbeat waits 30 s
  for an answer (textual-serve's 7.5 s ended sessions on a busy server); the
  apps run at a lower priority than the server;
- an end message for each way a session ends (quit, finished, opened in
  another tab, dropped, server stopping), shown in place of textual-serve's
  "Session ended", with what to do next.

textual-serve's page template is used with a title, the font, and two scripts
added (the terminal takes the keyboard; the end message), written to a private
temporary folder, not copied into this project.
"""

from __future__ import annotations

import asyncio
import atexit
import html
import ipaddress
import json
import logging
import secrets
import shlex
import shutil
import signal
import socket
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import aiohttp_jinja2
import jinja2
import textual_serve
from aiohttp import WSMsgType, web
from textual_serve.app_service import AppService
from textual_serve.server import Server

from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import StudyError
from evorobogami.study.online import (
    LinkError,
    estimate_wait_s,
    expected_session_s,
    link_secret,
    participant_finished,
    participant_from_link,
)

log = logging.getLogger("evorobogami.serve")

TEMPLATE = "app_index.html"
TITLE_TAG = "<title>{{ application.name }}</title>"
FONT_LINK = '<link\n      rel="stylesheet"\n      href="https://fonts.googleapis.com/css?family=Roboto%20Mono"\n    />'
FONT_FACE = """<style>
      @font-face {
        font-family: "Roboto Mono";
        src: url("{{ config.static.url }}fonts/RobotoMono-VariableFont_wght.ttf") format("truetype");
        font-weight: 100 700;
      }
    </style>"""
# xterm.js takes keys through a hidden textarea that it makes once the page has connected: focus it as soon
# as it is there (and again when the window gets the focus back), so typing reaches the app at once.
FOCUS_SCRIPT = """<script>
      (function focusTerminal() {
        const input = document.querySelector(".xterm-helper-textarea");
        if (input === null) { setTimeout(focusTerminal, 100); return; }
        input.focus();
        window.addEventListener("focus", () => input.focus());
      })();
    </script>"""
# The server sends ["evorobogami_end", {message, again}] before it closes the socket; textual.js ignores a
# message type it does not know. Its "Session ended. Restart" dialog then says what happened and what to do;
# a socket that closes without one was dropped (the network, or the server gone).
END_SCRIPT = """<script>
      (function () {
        const Original = window.WebSocket;
        const dropped = {message: DROPPED_MESSAGE, again: "Open the study again"};
        window.WebSocket = class extends Original {
          constructor(...args) {
            super(...args);
            let end = dropped;
            this.addEventListener("message", (event) => {
              if (typeof event.data !== "string") return;
              const [kind, data] = JSON.parse(event.data);
              if (kind === "evorobogami_end") end = data;
            });
            this.addEventListener("close", () => {
              const dialog = document.querySelector(".closed-dialog");
              dialog.querySelector(".message").textContent = end.message;
              const button = dialog.querySelector("button");
              button.textContent = end.again || "";
              button.style.display = end.again ? "block" : "none";
            });
          }
        };
      })();
    </script>"""
PAGE_STYLE = """<style>
      .closed-dialog .intro { flex-direction: column; height: auto; min-height: 240px; padding: 24px;
                              line-height: 1.5; }
      .closed-dialog .message { max-width: 560px; }
    </style>"""

# What the page says for each way a session ends ("again": the button that opens the link again, or none).
DROPPED = ("The connection to the study server was lost. Everything up to your last step is saved. "
           "To continue, open your study link again.")
ENDS: dict[str, tuple[str, str | None]] = {
    "quit": ("You left the study; your designs are saved. To continue where you left off, open your study "
             "link again.", "Continue the study"),
    "quit_typed": ("The study app has closed and your designs are saved. If you have not finished, open this "
                   "page again and type the same participant ID to continue.", "Open the study again"),
    "finished": ("The study is complete. Thank you for taking part! You can close this window.", None),
    "replaced": ("Your study was opened in another tab or window, and continues there. This one is closed; "
                 "to continue here instead, open your study link again.", "Continue here"),
    "server": ("The study server is restarting. Your designs are saved. Open your study link again in a few "
               "minutes to continue where you left off.", "Open the study again"),
    "failed": ("The study app could not start. Your designs are saved; please try again in a few minutes, "
               "or tell the researcher.", "Try again"),
}
# The server's heartbeat: a ping every HEARTBEAT_S, and the session ends when no pong came within half of it.
HEARTBEAT_S = 60.0
TICKET_LIFETIME_S = 600.0
MAX_TICKETS = 10_000
QUEUE_REFRESH_S = 5.0
REPLACE_TIMEOUT_S = 60.0
STARTING = "Starting the study…"
ALTERNATE_SCREEN = b"\x1b[?1049h"  # what a terminal app sends first: switch to the (blank) alternate screen
SHUTDOWN_WAIT_S = 60.0  # an app that is still starting reads its quit only once it is up
APP_NICENESS = 5  # the apps yield the CPU to the server, which must answer every page at once


def templates_with_title() -> Path:
    """A folder holding textual-serve's page template with a title, the local font and the page's scripts."""
    original = (Path(textual_serve.__file__).parent / "templates" / TEMPLATE).read_text(encoding="utf-8")
    if "<title>" not in original:
        original = original.replace("<head>", f"<head>\n    {TITLE_TAG}", 1)
    original = original.replace(FONT_LINK, FONT_FACE, 1)
    end_script = END_SCRIPT.replace("DROPPED_MESSAGE", json.dumps(DROPPED))
    original = original.replace("<script src=", f"{end_script}\n    {PAGE_STYLE}\n    <script src=", 1)
    original = original.replace("</body>", f"    {FOCUS_SCRIPT}\n  </body>", 1)
    folder = Path(tempfile.mkdtemp(prefix="evorobogami-serve-"))  # private (0700) to this user
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    (folder / TEMPLATE).write_text(original, encoding="utf-8")
    return folder


def listening_socket(host: str, port: int) -> socket.socket:
    """A socket listening on ``host``:``port`` (0: a free port), or StudyError naming the address and why not.

    Bound here, before the server starts, so that a port in use or a host that does not resolve is one line,
    and so that the port taken for 0 is known.
    """
    try:
        family, kind, proto, _name, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                                                 flags=socket.AI_PASSIVE)[0]
        sock = socket.socket(family, kind, proto)
    except OSError as exc:
        raise StudyError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
        sock.setblocking(False)
    except OSError as exc:
        sock.close()
        raise StudyError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
    return sock


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` resolves to is a loopback one (an unresolvable host is not)."""
    try:
        addresses = {info[4][0] for info in socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)}
    except OSError:
        return False
    return bool(addresses) and all(ipaddress.ip_address(str(address).split("%")[0]).is_loopback
                                   for address in addresses)


def origin_of(url: str) -> str:
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}".lower()


# ---------------------------------------------------------------- the waiting room


@dataclass(eq=False)
class Seat:
    """One browser tab: its socket, its participant (None: typed in the app), and its place."""

    websocket: web.WebSocketResponse
    participant_id: str | None
    width: int
    height: int
    arrived: float = field(default_factory=time.monotonic)
    admitted_at: float | None = None
    admitted: asyncio.Event = field(default_factory=asyncio.Event)
    app_ended: asyncio.Event = field(default_factory=asyncio.Event)
    end: str | None = None  # why the server ends it (a key of ENDS), once it does


class WaitingRoom:
    """At most ``capacity`` seats admitted at once; the others queue, first come first in."""

    def __init__(self, capacity: int, session_s: float) -> None:
        self.capacity = capacity
        self.session_s = session_s  # the mean time in the app, refined by each session that ends
        self._ended_sessions: list[float] = []
        self.admitted: list[Seat] = []
        self.queue: deque[Seat] = deque()
        self.changed = asyncio.Event()

    def arrive(self, seat: Seat) -> None:
        self.queue.append(seat)
        self._fill()

    def replace(self, old: Seat, new: Seat) -> None:
        """``new`` takes ``old``'s place, admitted or queued (the same participant in a new tab)."""
        if old in self.admitted:
            self.admitted[self.admitted.index(old)] = new
            new.admitted_at = time.monotonic()
            new.admitted.set()
        elif old in self.queue:
            self.queue[self.queue.index(old)] = new
        else:
            self.arrive(new)
        self._notify()

    def leave(self, seat: Seat) -> None:
        if seat in self.admitted:
            self.admitted.remove(seat)
            if seat.admitted_at is not None:
                self._ended_sessions.append(time.monotonic() - seat.admitted_at)
                self.session_s = sum(self._ended_sessions) / len(self._ended_sessions)
        elif seat in self.queue:
            self.queue.remove(seat)
        self._fill()

    def place(self, seat: Seat) -> int:
        return self.queue.index(seat) + 1

    def wait_s(self, seat: Seat) -> float:
        now = time.monotonic()
        remaining = [max(60.0, self.session_s - (now - (s.admitted_at or now))) for s in self.admitted]
        return estimate_wait_s(self.place(seat), remaining, self.session_s, self.capacity)

    def _fill(self) -> None:
        while self.queue and len(self.admitted) < self.capacity:
            seat = self.queue.popleft()
            seat.admitted_at = time.monotonic()
            self.admitted.append(seat)
            seat.admitted.set()
        self._notify()

    def _notify(self) -> None:
        self.changed.set()
        self.changed = asyncio.Event()


def minutes_text(seconds: float) -> str:
    minutes = max(1, round(seconds / 60))
    return "about a minute" if minutes == 1 else f"about {minutes} minutes"


def terminal_screen(width: int, height: int, lines: list[str]) -> bytes:
    """``lines`` drawn centred on a cleared terminal of ``width`` x ``height`` (what a queued tab sees)."""
    wrapped: list[str] = []
    for line in lines:
        words, current = line.split(" "), ""
        for word in words:
            if current and len(current) + 1 + len(word) > width - 4:
                wrapped.append(current)
                current = word
            else:
                current = f"{current} {word}" if current else word
        wrapped.append(current)
    top = max(1, (height - len(wrapped)) // 2)
    out = ["\x1b[0m\x1b[2J\x1b[?25l"]
    for row, line in enumerate(wrapped):
        column = max(1, (width - len(line)) // 2 + 1)
        style = "\x1b[1m" if row == 0 else ""
        out.append(f"\x1b[{top + row};{column}H{style}{line}\x1b[0m")
    return "".join(out).encode("utf-8")


# ---------------------------------------------------------------- the server


@dataclass(frozen=True)
class ServeOptions:
    config: StudyConfig
    command: list[str]  # the app's command line, without --participant
    public_url: str
    title: str
    other_origins: tuple[str, ...] = ()  # more addresses browsers may use (loopback's other names)


class StudyServer(Server):
    """textual-serve's server on a socket bound beforehand, with study links, a waiting room and clear ends."""

    def __init__(self, options: ServeOptions, *, sock: socket.socket, host: str, port: int) -> None:
        super().__init__(shlex.join(options.command), host=host, port=port, title=options.title,
                         public_url=options.public_url.rstrip("/"), templates_path=templates_with_title())
        self.options = options
        self.config = options.config
        self._sock = sock
        self._secret = link_secret(self.config.data_dir) if self.config.participant_id_from == "signed_link" \
            else None
        self._tickets: dict[str, tuple[str | None, float]] = {}
        self._by_participant: dict[str, Seat] = {}
        self._seats: set[Seat] = set()
        self._background: set[asyncio.Task[None]] = set()
        self.room: WaitingRoom | None = None  # made in the server's loop
        self._origins = {origin_of(self.public_url), *options.other_origins}

    # ------------------------------------------------------------ running

    def initialize_logging(self) -> None:
        """One line per event, with no client address, browser or participant ID (docs/study/online.md)."""
        logging.basicConfig(level=logging.INFO, format="serve: %(message)s", stream=sys.stdout)
        logging.getLogger("textual-serve").setLevel(logging.WARNING)

    def serve(self, debug: bool = False) -> None:
        """As ``Server.serve``, with aiohttp given the bound socket, and no access log (it names each client)."""
        self.debug = debug
        self.initialize_logging()
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        loop.add_signal_handler(signal.SIGINT, self.request_exit)
        loop.add_signal_handler(signal.SIGTERM, self.request_exit)
        web.run_app(self._make_app(), sock=self._sock, handle_signals=False, loop=loop, print=lambda *args: None,
                    access_log=None, shutdown_timeout=SHUTDOWN_WAIT_S)

    async def _make_app(self) -> web.Application:
        app = web.Application()
        aiohttp_jinja2.setup(app, loader=jinja2.FileSystemLoader(self.templates_path))
        app.add_routes([
            web.get("/", self.handle_index, name="index"),
            web.get("/ws/{ticket}", self.handle_websocket, name="websocket"),
            web.static("/static", self.statics_path, show_index=False, name="static"),
        ])
        app.on_startup.append(self.on_startup)
        app.on_shutdown.append(self.on_shutdown)
        return app

    async def on_startup(self, app: web.Application) -> None:
        self.room = WaitingRoom(self.config.max_participants_at_once, expected_session_s(self.config))

    async def on_shutdown(self, app: web.Application) -> None:
        """Each open tab is told the server is restarting; its app saves and ends as on a quit."""
        seats = list(self._seats)
        await asyncio.gather(*(self._end(seat, "server") for seat in seats), return_exceptions=True)
        # Then wait for their apps to save and end, so that none outlives the server.
        waits = [asyncio.ensure_future(seat.app_ended.wait()) for seat in seats]
        if waits:
            await asyncio.wait(waits, timeout=SHUTDOWN_WAIT_S)

    # ------------------------------------------------------------ the page

    async def handle_index(self, request: web.Request) -> web.StreamResponse:
        try:
            participant_id = participant_from_link(request.query, self.config, self._secret)
        except LinkError as exc:
            return notice_page(self.title, "Study link", str(exc), status=403)
        if participant_id is not None and await asyncio.to_thread(
                participant_finished, self.config.data_dir, participant_id):
            return finished_page(self.title, self.config)
        now = time.monotonic()
        self._tickets = {k: v for k, v in self._tickets.items() if now - v[1] < TICKET_LIFETIME_S}
        while len(self._tickets) >= MAX_TICKETS:  # a flood of page loads: the oldest unused ones go first
            del self._tickets[next(iter(self._tickets))]
        ticket = secrets.token_urlsafe(24)
        self._tickets[ticket] = (participant_id, now)
        static_url = f"{self.public_url}/static/"
        scheme = "wss" if self.public_url.startswith("https") else "ws"
        context = {
            "font_size": 16,
            "app_websocket_url": f"{scheme}:{self.public_url.split(':', 1)[1]}/ws/{ticket}",
            "config": {"static": {"url": static_url}},
            "application": {"name": self.title},
        }
        response = aiohttp_jinja2.render_template(TEMPLATE, request, context)
        response.headers.update(SECURITY_HEADERS)
        return response

    # ------------------------------------------------------------ the socket

    def _origin_allowed(self, request: web.Request) -> bool:
        # Only the study's own address: not whatever Host the request names, which a page on another
        # site can make point here (DNS rebinding).
        return request.headers.get("Origin", "").lower() in self._origins

    async def handle_websocket(self, request: web.Request) -> web.WebSocketResponse:
        if not self._origin_allowed(request):
            raise web.HTTPForbidden(text="This page may only be opened from the study's own address.")
        entry = self._tickets.pop(request.match_info["ticket"], None)
        if entry is None or time.monotonic() - entry[1] > TICKET_LIFETIME_S:
            raise web.HTTPForbidden(text="This page has expired: open your study link again.")
        participant_id = entry[0]
        websocket = web.WebSocketResponse(heartbeat=HEARTBEAT_S)
        await websocket.prepare(request)
        seat = Seat(websocket, participant_id, width=_size(request.query.get("width"), 80),
                    height=_size(request.query.get("height"), 24))
        assert self.room is not None
        self._seats.add(seat)
        previous = self._by_participant.get(participant_id) if participant_id is not None else None
        try:
            if previous is not None:
                self._by_participant[participant_id] = seat  # type: ignore[index]
                self.room.replace(previous, seat)
                await self._end(previous, "replaced")
            else:
                if participant_id is not None:
                    self._by_participant[participant_id] = seat
                self.room.arrive(seat)
            await self._run_seat(seat, previous)
        finally:
            self._seats.discard(seat)
            if participant_id is not None and self._by_participant.get(participant_id) is seat:
                del self._by_participant[participant_id]
            if seat.end != "replaced":
                self.room.leave(seat)
            seat.app_ended.set()
            log.info("%d in the study, %d waiting", len(self.room.admitted), len(self.room.queue))
        return websocket

    async def _run_seat(self, seat: Seat, previous: Seat | None) -> None:
        """Wait in the queue (answering the page), then run the app until the tab or the app ends."""
        assert self.room is not None
        log.info("%d in the study, %d waiting", len(self.room.admitted), len(self.room.queue))
        if not seat.admitted.is_set():
            queued = asyncio.create_task(self._show_queue(seat))
            try:
                if not await self._wait_for(seat.admitted, seat):
                    return
            finally:
                queued.cancel()
        await seat.websocket.send_bytes(self._starting_screen(seat))
        if previous is not None:  # the same participant's app in the older tab: it saves and ends first
            with _suppressed_timeout():
                await asyncio.wait_for(previous.app_ended.wait(), REPLACE_TIMEOUT_S)
        if seat.websocket.closed:
            return
        if seat.participant_id is not None and await asyncio.to_thread(
                participant_finished, self.config.data_dir, seat.participant_id):
            await self._end(seat, "finished")  # finished in another tab since this page was opened
            return
        await self._run_app(seat)

    def _starting_screen(self, seat: Seat) -> bytes:
        return terminal_screen(seat.width, seat.height, [self.title, STARTING])

    async def _wait_for(self, event: asyncio.Event, seat: Seat) -> bool:
        """Answer the page (pings, sizes) until ``event`` is set (True) or the tab closed (False)."""
        waiting = asyncio.create_task(event.wait())
        try:
            while not event.is_set():
                receiving = asyncio.create_task(seat.websocket.receive())
                done, _ = await asyncio.wait({waiting, receiving}, return_when=asyncio.FIRST_COMPLETED)
                if receiving not in done:
                    receiving.cancel()
                    break
                message = receiving.result()
                if message.type != WSMsgType.TEXT:
                    return False  # closed, closing or an error
                await self._answer(seat, message.data)
            return True
        finally:
            waiting.cancel()

    async def _answer(self, seat: Seat, data: str) -> None:
        with _suppressed_bad_message():
            kind, value = json.loads(data)[:2]
            if kind == "resize":
                seat.width, seat.height = _size(value["width"], 80), _size(value["height"], 24)
            elif kind == "ping":
                with _suppressed_closed():
                    await seat.websocket.send_json(["pong", value])

    async def _show_queue(self, seat: Seat) -> None:
        assert self.room is not None
        while not seat.websocket.closed and seat in self.room.queue:
            place = self.room.place(seat)
            lines = [self.title, "",
                     f"The study is full at the moment: you are number {place} in the queue.",
                     f"Your turn comes in {minutes_text(self.room.wait_s(seat))}.",
                     "", "Please keep this page open: it lets you in by itself."]
            await seat.websocket.send_bytes(terminal_screen(seat.width, seat.height, lines))
            changed = self.room.changed
            with _suppressed_timeout():
                await asyncio.wait_for(changed.wait(), QUEUE_REFRESH_S)

    async def _run_app(self, seat: Seat) -> None:
        command = list(self.options.command)
        if seat.participant_id is not None:
            command += ["--participant", seat.participant_id]

        drawn = False
        starting_shown_again = False

        async def draw(data: bytes) -> None:
            nonlocal drawn, starting_shown_again
            drawn = True
            await seat.websocket.send_bytes(data)
            # The app switches the page's terminal to its blank alternate screen seconds before it draws its
            # first screen (more on a busy server): "Starting the study…" is drawn there too, until that screen.
            if not starting_shown_again and ALTERNATE_SCREEN in data:
                starting_shown_again = True
                await seat.websocket.send_bytes(self._starting_screen(seat))

        async def app_closed() -> None:  # the app ended by itself: quit, finished, or it never started
            if seat.websocket.closed:
                return
            if seat.end is None:
                if not drawn:
                    seat.end = "failed"
                elif seat.participant_id is None:
                    seat.end = "quit_typed"
                else:
                    finished = await asyncio.to_thread(participant_finished, self.config.data_dir,
                                                       seat.participant_id)
                    seat.end = "finished" if finished else "quit"
            await self._send_end(seat)
            await seat.websocket.close()

        service = AppService(
            shlex.join(["nice", "-n", str(APP_NICENESS), *command]),
            write_bytes=draw, write_str=seat.websocket.send_str, close=app_closed,
            download_manager=self.download_manager,
        )
        await service.start(seat.width, seat.height)
        # An app whose output ends without its "exit" (it failed to start, or was killed) ends the page too.
        assert service._task is not None
        ended = asyncio.ensure_future(asyncio.shield(service._task))
        ended.add_done_callback(lambda _task: self._later(app_closed()))
        try:
            await self._process_messages(seat.websocket, service)
        except (ConnectionResetError, AssertionError, ValueError, TypeError, KeyError, IndexError):
            pass  # a closed or misbehaving page: the app is stopped below, which saves
        finally:
            await service.stop()
            process = service._process  # its output has ended; the process itself (saving) may take a moment
            if process is not None:
                with _suppressed_timeout():
                    await asyncio.wait_for(process.wait(), SHUTDOWN_WAIT_S)

    def _later(self, coroutine: Any) -> None:
        task = asyncio.ensure_future(coroutine)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _end(self, seat: Seat, why: str) -> None:
        """End ``seat`` by the server (replaced by a new tab, the server stopping): tell the page, close it."""
        seat.end = why
        await self._send_end(seat)
        await seat.websocket.close()

    async def _send_end(self, seat: Seat) -> None:
        message, again = ENDS[seat.end or "quit"]
        if seat.end == "finished":
            message = finished_text(self.config)
        with _suppressed_closed():
            await seat.websocket.send_json(["evorobogami_end", {"message": message, "again": again}])


SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",  # the link (its key) is not sent to any address the page opens
    "X-Frame-Options": "DENY",
}


def finished_text(config: StudyConfig) -> str:
    text = "The study is complete. Thank you for taking part!"
    if config.completion_code:
        text += f" Your completion code is {config.completion_code}."
    return text + ("" if config.completion_url else " You can close this window.")


def notice_page(title: str, heading: str, text: str, *, status: int = 200, link: str | None = None) -> web.Response:
    """A page of text in the study's colours (no app): a refused link, a finished participant."""
    extra = ""
    if link:
        extra = f'<p><a href="{html.escape(link)}">Go back to the recruitment site</a></p>'
    body = f"""<!DOCTYPE html>
<html lang="en">
  <head>
    <meta charset="utf-8">
    <title>{html.escape(title)}</title>
    <style>
      body {{ background: #0c181f; color: rgba(255, 255, 255, 0.95); font-family: sans-serif; display: flex;
              align-items: center; justify-content: center; min-height: 100vh; margin: 0; }}
      main {{ background: #12232d; max-width: 640px; padding: 32px; margin: 32px; line-height: 1.5; }}
      a {{ color: #ac5af4; }}
    </style>
  </head>
  <body><main><h1>{html.escape(heading)}</h1><p>{html.escape(text)}</p>{extra}</main></body>
</html>
"""
    return web.Response(text=body, status=status, content_type="text/html", headers=SECURITY_HEADERS)


def finished_page(title: str, config: StudyConfig) -> web.Response:
    return notice_page(title, "Study complete", finished_text(config), link=config.completion_url or None)


def _size(value: Any, default: int) -> int:
    try:
        return max(1, min(1000, int(value)))
    except (TypeError, ValueError):
        return default


class _Suppressed:
    def __init__(self, *kinds: type[BaseException]) -> None:
        self.kinds = kinds

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind: type[BaseException] | None, *_rest: object) -> bool:
        return kind is not None and issubclass(kind, self.kinds)


def _suppressed_timeout() -> _Suppressed:
    return _Suppressed(TimeoutError)


def _suppressed_closed() -> _Suppressed:
    return _Suppressed(ConnectionResetError, RuntimeError)


def _suppressed_bad_message() -> _Suppressed:
    return _Suppressed(ValueError, TypeError, KeyError, IndexError)


# ---------------------------------------------------------------- the command


def run_serve(args: Any) -> int:
    """`evorobogami serve`: check the options and the config, then serve until SIGINT / SIGTERM."""
    from evorobogami.study.config import load_config
    from evorobogami.tui.app import STUDY_TITLE

    max_port = 65535
    if not 0 <= args.port <= max_port:
        raise StudyError(f"--port must be in [0, {max_port}] (0: a free port), got {args.port}")
    loopback = is_loopback(args.host)
    if not loopback and not args.public:
        raise StudyError(f"--host {args.host} is not a loopback address and the study has no login; keep it on "
                         "127.0.0.1 behind an SSH tunnel or a proxy, or pass --public to let anyone who can reach "
                         "the port take part")
    if args.public and not args.public_url:
        raise StudyError("--public needs --public-url, the address browsers open (e.g. https://study.example.org/): "
                         "the page connects back to it")
    if args.public_url and (urlsplit(args.public_url).scheme not in ("http", "https")
                            or not urlsplit(args.public_url).netloc):
        raise StudyError(f"--public-url must be http://... or https://..., got {args.public_url!r}")
    config = load_config(args.config, overrides={"data_dir": Path(args.data)} if args.data else None)
    if config.data_dir.exists() and not config.data_dir.is_dir():
        raise StudyError(f"--data {config.data_dir} is not a folder")
    command = [sys.executable, "-m", "evorobogami.cli", "study", "--data", str(config.data_dir.resolve())]
    if args.config:
        command += ["--config", str(Path(args.config).resolve())]
    if args.no_preview:
        command.append("--no-preview")
    sock = listening_socket(args.host, args.port)
    port = sock.getsockname()[1]
    shown = f"[{args.host}]" if ":" in args.host else args.host
    public_url = args.public_url or f"http://{shown}:{port}"
    # Without --public-url on loopback, a browser on this machine may name it any of loopback's ways.
    other = () if args.public_url or not loopback else tuple(
        f"http://{name}:{port}" for name in ("127.0.0.1", "localhost", "[::1]"))
    server = StudyServer(ServeOptions(config, command, public_url, STUDY_TITLE, other), sock=sock, host=args.host,
                         port=port)
    if not loopback:
        who = ("can take part in the study (there is no login)" if config.participant_id_from == "typed"
               else "can open the study page; only a study link opens the study")
        print(f"warning: serving on {args.host}:{port} with --public: anyone who can reach this port {who}",
              file=sys.stderr, flush=True)
    modes = {"typed": "participants type their ID", "signed_link": "signed links only (evorobogami links)",
             "url_parameter": f"the ID from the link's {config.participant_url_parameter} parameter"}
    print(f"serve: listening on {args.host}:{port}; browsers open {server.public_url}; "
          f"{modes[config.participant_id_from]}; at most {config.max_participants_at_once} at once", flush=True)
    server.serve()
    return 0
