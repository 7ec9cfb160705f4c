"""Messages the study app's screens post upward; the app owns the session and acts on them.

Typed, so the app reacts to what a screen asks for and never reads a
screen's internals.
"""

from __future__ import annotations

from textual.message import Message

from evorobogami.sim.design import Design


class ParticipantEntered(Message):
    """A valid participant ID was entered: the app opens (or offers to take over) the session."""

    def __init__(self, participant_id: str) -> None:
        super().__init__()
        self.participant_id = participant_id


class ConsentGiven(Message):
    """The participant read the consent text and agreed."""


class SimulateRequested(Message):
    """Simulate ``design`` on ``env`` (the screen checked the budget and the gap)."""

    def __init__(self, design: Design, env: str) -> None:
        super().__init__()
        self.design = design
        self.env = env


class LoadRequested(Message):
    """Make one of my earlier designs in this environment current (``version`` counts from 0)."""

    def __init__(self, version: int) -> None:
        super().__init__()
        self.version = version


class StageFinished(Message):
    """Leave this screen's stage: end the tutorial or the practice, or end this environment."""
