"""Welcome: the participant ID (unless given on the command line) and the consent text.

The ID is checked with ``study.participant.validate_participant_id`` as it is
entered; the app opens the session and reports back any problem (the ID
is in use in another process, or has finished the study) with ``show_error``.
"""

from __future__ import annotations

from evorobogami.study.errors import StudyError
from evorobogami.study.participant import validate_participant_id
from textual import on
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Button, Footer, Header, Input, Label, Static


def reflow(text: str) -> str:
    """Join the hard-wrapped lines of each paragraph (a TOML string keeps its line breaks) so it wraps to the width."""
    paragraphs = [" ".join(line.strip() for line in block.splitlines()) for block in text.strip().split("\n\n")]
    return "\n\n".join(paragraphs)


class WelcomeScreen(Screen[None]):

    class Accepted(Message):
        """The participant (``participant_id``) read the consent text and agreed."""

        def __init__(self, participant_id: str) -> None:
            super().__init__()
            self.participant_id = participant_id

    def __init__(self, *, consent_text: str, participant_id: str | None = None) -> None:
        super().__init__()
        self.consent_text = consent_text
        self.fixed_participant_id = participant_id

    def compose(self) -> ComposeResult:
        yield Header(icon="")
        with Vertical(id="welcome-body"):
            yield Static("Welcome to the EvoRobogami robot design study.", id="welcome-title")
            with Horizontal(id="participant-row"):
                yield Label("Participant ID", id="participant-label")
                if self.fixed_participant_id is None:
                    yield Input(placeholder="e.g. P07 (letters, digits, - and _)", id="participant-id", compact=True)
                else:
                    yield Static(self.fixed_participant_id, id="participant-fixed")
            yield Static("", id="participant-error")
            with VerticalScroll(id="consent"):
                yield Static(reflow(self.consent_text), id="consent-text")
            yield Button("I agree: start", id="accept", variant="primary", compact=True)
        yield Footer()

    def on_mount(self) -> None:
        self.title = "EvoRobogami"
        self.sub_title = "Welcome"
        if self.fixed_participant_id is None:
            self.query_one("#participant-id", Input).focus()
        else:
            self.query_one("#accept", Button).focus()

    def show_error(self, message: str) -> None:
        self.query_one("#participant-error", Static).update(message)
        self.query_one("#participant-error").add_class("-error")

    def _checked_id(self) -> str | None:
        if self.fixed_participant_id is not None:
            return self.fixed_participant_id
        text = self.query_one("#participant-id", Input).value
        try:
            participant_id = validate_participant_id(text)
        except StudyError as exc:
            self.show_error(str(exc))
            self.query_one("#participant-id", Input).focus()
            return None
        self.query_one("#participant-error", Static).update("")
        return participant_id

    @on(Input.Submitted, "#participant-id")
    def _id_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        if self._checked_id() is not None:
            self.query_one("#consent").focus()

    @on(Button.Pressed, "#accept")
    def _accept_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_accept()

    def action_accept(self) -> None:
        participant_id = self._checked_id()
        if participant_id is not None:
            self.post_message(self.Accepted(participant_id))
