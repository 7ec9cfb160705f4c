"""A yes/no question in a modal dialog; dismisses with True or False.

The study stays visible (dimmed) behind it, and a line under the buttons says
the keys. A question whose Yes cannot be undone is asked with No focused, so
an Enter pressed out of habit keeps the participant where they are.
"""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Footer, Static


def key_hint(yes: str, no: str) -> str:
    """The keys in words: 'y: take over · n or Esc: cancel · Enter: the highlighted button'."""
    return f"y: {yes.lower()} · n or Esc: {no.lower()} · Enter: the highlighted button"


class ConfirmScreen(ModalScreen[bool]):
    # Out of the footer: the line under the buttons says the keys with the buttons' own words (a footer's
    # "y Yes n No" beside buttons named "Take over" and "Cancel" said two different things).
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "Yes", show=False),
        Binding("n", "answer(False)", "No", show=False),
        Binding("escape", "answer(False)", "No", show=False),
        Binding("left,right", "app.focus_next", show=False),  # the two buttons side by side: the arrows switch
    ]

    def __init__(self, question: str, *, yes: str = "Yes", no: str = "No", default_yes: bool = True) -> None:
        super().__init__()
        self.question = question
        self.yes_label = yes
        self.no_label = no
        self.default_yes = default_yes

    def compose(self) -> ComposeResult:
        with Vertical(id="confirm-dialog"):
            yield Static(self.question, id="confirm-question")
            with Horizontal(id="confirm-buttons"):
                # The default answer is the one in colour, and it has the focus.
                yield Button(self.yes_label, id="confirm-yes", variant="primary" if self.default_yes else "default",
                             compact=True)
                yield Button(self.no_label, id="confirm-no", variant="default" if self.default_yes else "primary",
                             compact=True)
            yield Static(key_hint(self.yes_label, self.no_label), id="confirm-keys")
        yield Footer(compact=True)  # its own keys, in place of the keys of the screen behind, which do not work now

    def on_mount(self) -> None:
        self.query_one("#confirm-yes" if self.default_yes else "#confirm-no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.dismiss(event.button.id == "confirm-yes")

    def action_answer(self, answer: bool) -> None:
        self.dismiss(answer)
