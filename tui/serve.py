"""The study app in browsers: textual-serve with the study's title on the browser tab.

Each browser tab runs its own ``evorobogami study`` process (textual-serve's
model). textual-serve's page has no ``<title>``, so a tab showed no name, and
nothing gives its terminal the keyboard, so what a participant typed went to
the page's body until they clicked into it. Its template is used with a title
and a script that focuses the terminal added, written to a private temporary
folder, not copied into this project.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import textual_serve
from textual_serve.server import Server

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


def study_server(command: str, *, host: str, port: int, title: str, public_url: str | None = None) -> Server:
    return Server(
        command, host=host, port=port, title=title, public_url=public_url, templates_path=templates_with_title()
    )
