"""The study app in browsers: textual-serve with the study's title on the browser tab.

Each browser tab runs its own ``evorobogami study`` process (textual-serve's
model). textual-serve's page has no ``<title>``, so a tab showed no name, and
nothing gives its terminal the keyboard, so what a participant typed went to
the page's body until they clicked into it. Its template is used with a title
and a script that focuses the terminal added, written to a private temporary
folder, not copied into this project.
"""

from __future__ import annotations

import asyncio
import atexit
import ipaddress
import shutil
import signal
import socket
import tempfile
from pathlib import Path

import textual_serve
from aiohttp import web
from textual_serve.server import Server

from evorobogami.study.errors import StudyError

TEMPLATE = "app_index.html"
TITLE_TAG = "<title>{{ application.name }}</title>"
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


def templates_with_title() -> Path:
    """A folder holding textual-serve's page template with a ``<title>`` naming the application."""
    original = (Path(textual_serve.__file__).parent / "templates" / TEMPLATE).read_text(encoding="utf-8")
    if "<title>" not in original:
        original = original.replace("<head>", f"<head>\n    {TITLE_TAG}", 1)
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
    return bool(addresses) and all(ipaddress.ip_address(address.split("%")[0]).is_loopback for address in addresses)


class StudyServer(Server):
    """textual-serve's server on a socket bound beforehand (``listening_socket``), so its real port is shown."""

    def __init__(self, command: str, *, sock: socket.socket, **options: object) -> None:
        super().__init__(command, **options)  # type: ignore[arg-type]
        self._sock = sock

    def serve(self, debug: bool = False) -> None:
        """As ``Server.serve``, with aiohttp given the bound socket instead of a host and port."""
        self.debug = debug
        self.initialize_logging()
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        loop.add_signal_handler(signal.SIGINT, self.request_exit)
        loop.add_signal_handler(signal.SIGTERM, self.request_exit)
        web.run_app(self._make_app(), sock=self._sock, handle_signals=False, loop=loop, print=lambda *args: None)


def study_server(command: str, *, host: str, port: int, title: str, public_url: str | None = None) -> StudyServer:
    sock = listening_socket(host, port)
    real_port = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host
    return StudyServer(
        command, sock=sock, host=host, port=real_port, title=title,
        public_url=public_url or f"http://{shown}:{real_port}", templates_path=templates_with_title(),
    )
