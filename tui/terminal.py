"""What the study app does about the participant's terminal: its title, and a paste that never ends.

- The title. textual-image asks the terminal which image protocol it speaks
  with a kitty graphics query (an APC string, ``ESC _ G ... ESC \\``) when it
  is imported. tmux and screen take any APC string as the window title, so
  without this the title stays "Gi=...,a=q,t=d,f=24;AAAA" for the whole
  session. ``set_title`` puts the study's name there once the query is done.
- A lone bracketed-paste start. Textual holds back every key that follows
  ``ESC [200~`` until ``ESC [201~`` arrives, ctrl+q included. A terminal that
  sends the start and never the end (a glitch, a paste of escape codes) would
  leave the participant with an app that answers nothing. ``PasteGuardParser``
  ends such a paste once no input has come for ``PASTE_IDLE_LIMIT_S``: what was
  held arrives as a paste and the keys work again.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import IO

from textual import _xterm_parser
from textual.drivers import linux_driver, web_driver
from textual.message import Message

# A real paste's end marker follows its text within milliseconds, even over a slow link (it arrives with
# the text, or with the next read); a second of silence inside a paste means it is not coming.
PASTE_IDLE_LIMIT_S = 1.0
_START, _END = _xterm_parser.BRACKETED_PASTE_START, _xterm_parser.BRACKETED_PASTE_END


def set_title(stream: IO[str], title: str) -> None:
    """Set the terminal's window title (OSC 2); tmux shows it as the pane's title."""
    stream.write(f"\x1b]2;{title}\x07")
    stream.flush()


class PasteGuardParser(_xterm_parser.XTermParser):
    """Textual's input parser, with a bracketed paste ended after ``PASTE_IDLE_LIMIT_S`` without input."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._paste_input_at: float | None = None  # when input last came inside an unfinished paste
        self._tail = ""  # the end of the previous read: a marker may be split between two reads

    def feed(self, data: str) -> Iterable[Message]:
        self._follow_markers(data)
        return super().feed(data)

    def tick(self) -> Iterable[Message]:
        """Called about every 0.1 s by the driver's input thread (Textual's own timeouts are checked here)."""
        since = self._paste_input_at
        if since is not None and time.monotonic() - since > PASTE_IDLE_LIMIT_S:
            self._paste_input_at = None
            yield from super().feed(_END)  # as if the terminal had sent it
        yield from super().tick()

    def _follow_markers(self, data: str) -> None:
        seen = self._tail + data
        self._tail = seen[-(len(_START) - 1):]
        start, end = seen.rfind(_START), seen.rfind(_END)
        if start > end:
            self._paste_input_at = time.monotonic()
        elif end > start:
            self._paste_input_at = None
        elif self._paste_input_at is not None and data:
            self._paste_input_at = time.monotonic()  # a long paste still arriving


def install_paste_guard() -> None:
    """Make Textual's terminal and browser drivers read input with ``PasteGuardParser`` (this process only).

    The drivers build their parser from the name ``XTermParser`` in their own modules, with no hook to
    pass another; replacing that name is the one place to change it.
    """
    for module in (linux_driver, web_driver):
        if getattr(module, "XTermParser", None) is _xterm_parser.XTermParser:
            module.XTermParser = PasteGuardParser  # type: ignore[attr-defined]  # the drivers import it by name
