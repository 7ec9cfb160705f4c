"""Consent: the consent text and "I agree"; shown once, until the participant agrees.

Enter agrees wherever the focus is (it starts in the text, so that the arrow
keys scroll it), and the footer says so; "I do not agree" (d) leaves, after
a question, with nothing stored. For a new participant the agreement
is the moment their folder, number and log are created.

The text scrolls in its box; a line under it says whether there is more
below, so its end is never hidden behind a small scrollbar only.
"""

from __future__ import annotations

from typing import ClassVar

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import Screen
from textual.widgets import Button, Footer, Header, Static

from evorobogami.tui.messages import ConsentGiven

MORE_BELOW = "▼ More below: scroll with ↓ / PgDn or the mouse wheel"
END_OF_TEXT = "End of the text."


def reflow(text: str) -> str:
    """Join the hard-wrapped lines of each paragraph (a TOML string keeps its line breaks) so it wraps to the width."""
    paragraphs = [" ".join(line.strip() for line in block.splitlines()) for block in text.strip().split("\n\n")]
    return "\n\n".join(paragraphs)


DECLINE_QUESTION = "Leave without taking part? Nothing about you is stored."


class ConsentScreen(Screen[None]):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "accept", "I agree: start"),
        Binding("d", "decline", "I do not agree"),
    ]

    def __init__(self, *, consent_text: str, participant_id: str) -> None:
        super().__init__()
        self.consent_text = consent_text
        self.participant_id = participant_id

    def compose(self) -> ComposeResult:
        yield Header(icon="")
        with Vertical(id="consent-body"):
            with VerticalScroll(id="consent"):
                yield Static(reflow(self.consent_text), id="consent-text")
            yield Static(MORE_BELOW, id="consent-more")
            with Horizontal(id="consent-buttons"):
                yield Button("I agree: start", id="accept", variant="primary", compact=True)
                yield Button("I do not agree: leave", id="decline", compact=True)
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.title = self.app.title
        self.sub_title = f"Consent · {self.participant_id}"
        scroll = self.query_one("#consent", VerticalScroll)
        scroll.focus()
        self.watch(scroll, "scroll_y", self._show_more_hint)
        self.watch(scroll, "max_scroll_y", self._show_more_hint)

    def _show_more_hint(self, _value: float = 0.0) -> None:
        scroll = self.query_one("#consent", VerticalScroll)
        more = scroll.scroll_y < scroll.max_scroll_y
        hint = self.query_one("#consent-more", Static)
        hint.update(MORE_BELOW if more else END_OF_TEXT)
        hint.set_class(more, "-more")

    @on(Button.Pressed, "#accept")
    def _accept_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_accept()

    def action_accept(self) -> None:
        self.post_message(ConsentGiven())

    @on(Button.Pressed, "#decline")
    def _decline_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_decline()

    def action_decline(self) -> None:
        """Leave without agreeing (asked first): the app ends, having stored nothing about the participant."""
        from evorobogami.tui.screens.confirm import ConfirmScreen

        self.app.push_screen(
            ConfirmScreen(DECLINE_QUESTION, yes="Leave", no="Back to the text", default_yes=False),
            lambda leave: self.app.exit() if leave else None,
        )
