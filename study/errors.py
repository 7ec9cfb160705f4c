"""Errors a user can cause in study/, with a message meant for a person."""

from __future__ import annotations

from datetime import datetime

from evorobogami.errors import EvorobogamiError


class StudyError(EvorobogamiError):
    """A bad study config, participant ID, data folder, log or replay script."""


class ConfigError(StudyError, ValueError):
    """The study config file or an override is malformed; the message names the key."""


class ParticipantError(StudyError, ValueError):
    """A participant ID is not allowed (it must never become a path)."""


class LogFormatError(StudyError):
    """A capture log written in a format version this code cannot read."""


class SessionLockedError(StudyError):
    """Another process holds this participant's session: ``pid`` and ``since`` (aware datetime) if known."""

    def __init__(self, message: str, *, participant_id: str, pid: int | None = None,
                 since: datetime | None = None) -> None:
        super().__init__(message)
        self.participant_id = participant_id
        self.pid = pid
        self.since = since


class StudyCompleteError(StudyError):
    """The participant already finished the study and cannot redo it."""


class ProtocolError(StudyError):
    """An action that the protocol does not allow at this stage (or with no budget left)."""


class ReplayScriptError(StudyError, ValueError):
    """A replay script is malformed; the message names the step."""


class StorageError(StudyError):
    """The data folder could not be written (a full disk, a read-only folder): ``str()`` has the file and the cause,
    for errors.log and the experimenter; ``participant_message`` says it without paths, for the participant."""

    participant_message = ("Your last step could not be saved: the study computer has a storage problem. "
                           "Everything saved before is kept; please tell the experimenter.")
