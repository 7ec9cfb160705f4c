"""Welcome: the participant ID (unless given on the command line).

The ID is checked with ``study.participant.validate_participant_id`` as it is
entered; Enter (or Continue) on a valid ID posts ``ParticipantEntered`` and
the app opens the session at once, so a lock held by another connection or
a finished study is reported here, before the consent text (a new
participant's session writes nothing until they consent). The app shows
any problem with ``show_error``, worded by ``participant_message`` (a finished
participant is told so without the data folder's path). Nothing exists yet on
this screen, so it offers no "Save & quit" (ctrl+q still quits).
"""

from __future__ import annotations

from textual import on
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import Button, Header, Input, Label, Static

from evorobogami.study.errors import StudyCompleteError, StudyError
from evorobogami.study.participant import validate_participant_id
from evorobogami.tui.messages import ParticipantEntered

ID_HINT = "ASCII letters, digits, - and _; e.g. P07"


def participant_message(error: StudyError, participant_id: str) -> str:
    """What the welcome screen says about ``error``: a finished participant without the data folder's path."""
    if isinstance(error, StudyCompleteError):
        return (f"The study is already complete for {participant_id}: thank you! A finished participant cannot "
                "take part again.")
    return str(error)


class WelcomeScreen(Screen[None]):
    def compose(self) -> ComposeResult:
        yield Header(icon="")
        with Vertical(id="welcome-body"):
            yield Static("Welcome to the EvoRobogami robot design study.", id="welcome-title")
            yield Static("Please type the participant ID you were given, then press Enter.", id="welcome-help")
            with Horizontal(id="participant-row"):
                yield Label("Participant ID", id="participant-label")
                # No max_length: an ID that is too long is refused with the limit named, never cut silently.
                yield Input(placeholder=ID_HINT, id="participant-id", compact=True)
            yield Static("", id="participant-error")
            yield Button("Continue", id="continue", variant="primary", compact=True)

    def on_mount(self) -> None:
        self.title = self.app.title
        self.sub_title = "Welcome"
        self.query_one("#participant-id", Input).focus()

    def show_error(self, message: str) -> None:
        error = self.query_one("#participant-error", Static)
        error.update(message)
        error.set_class(bool(message), "-error")
        self.query_one("#participant-id", Input).focus()

    def _checked_id(self) -> str | None:
        text = self.query_one("#participant-id", Input).value
        try:
            participant_id = validate_participant_id(text)
        except StudyError as exc:
            self.show_error(str(exc))
            return None
        self.show_error("")
        return participant_id

    @on(Input.Submitted, "#participant-id")
    @on(Button.Pressed, "#continue")
    def _submitted(self, event: Input.Submitted | Button.Pressed) -> None:
        event.stop()
        participant_id = self._checked_id()
        if participant_id is not None:
            self.post_message(ParticipantEntered(participant_id))
