"""Notices that stand in front of the study: the window is too small, or something went wrong."""

from __future__ import annotations

from typing import Any, ClassVar

from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.notifications import Notification, Notify, SeverityLevel
from textual.screen import ModalScreen
from textual.widgets import Button, Footer, Static

MIN_COLUMNS, MIN_ROWS = 80, 24
SOMETHING_WENT_WRONG = "Something went wrong; your designs are saved; please tell the experimenter."


class ReplacingNotice:
    """A notice that replaces its own previous showing instead of stacking another toast.

    For answers to a key pressed again and again (s during the wait between simulations): one toast, with
    the latest text, instead of a column of "Please wait N s" that covers the walk and the last leg.
    """

    def __init__(self) -> None:
        self._shown: Notification | None = None

    def show(self, app: App[Any], message: str, *, severity: SeverityLevel = "information",
             timeout_s: float = 4.0) -> None:
        if self._shown is not None and self._shown in app._notifications:
            # Textual has no public call to withdraw one notification (only all of them, which would also
            # take away a "welcome back" or a warning still being read).
            app._unnotify(self._shown, refresh=False)
        self._shown = Notification(message, severity=severity, timeout=timeout_s)
        app.post_message(Notify(self._shown))


def enlarge_text(columns: int, rows: int) -> str:
    return (
        f"Please enlarge the window to at least {MIN_COLUMNS}x{MIN_ROWS}\n"
        f"(it is {columns}x{rows} now). The study goes on when it is big enough."
    )


class EnlargeScreen(ModalScreen[None]):
    """Shown while the terminal is smaller than the study needs; the app removes it once it is enlarged."""

    def __init__(self, columns: int, rows: int) -> None:
        super().__init__()
        self._text = enlarge_text(columns, rows)

    def compose(self) -> ComposeResult:
        yield Static(self._text, id="enlarge-text")

    def show_size(self, columns: int, rows: int) -> None:
        self.query_one("#enlarge-text", Static).update(enlarge_text(columns, rows))


class ErrorScreen(ModalScreen[None]):
    """The participant's view of an unexpected error (the traceback is in errors.log, never on screen)."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("q,escape", "quit", "Quit")]

    def compose(self) -> ComposeResult:
        with Vertical(id="error-dialog"):
            yield Static(SOMETHING_WENT_WRONG, id="error-text")
            yield Button("Quit", id="error-quit", variant="error", compact=True)
            yield Static("Enter, q or Esc quits", id="error-keys")
        yield Footer(compact=True)  # its own key, in place of the keys of the screen behind, which do not work now

    def on_mount(self) -> None:
        self.query_one("#error-quit", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_quit()

    def action_quit(self) -> None:
        self.app.exit(return_code=1)
