"""Participant IDs: short names that are safe as folder names, never paths."""

from __future__ import annotations

import re

from evorobogami.study.errors import ParticipantError

MAX_ID_LENGTH = 64
_ID_PATTERN = re.compile(rf"[A-Za-z0-9_-]{{1,{MAX_ID_LENGTH}}}")


def validate_participant_id(text: object) -> str:
    """Return the ID unchanged if it is 1-64 ASCII letters, digits, '-' or '_'; else ParticipantError."""
    if not isinstance(text, str):
        raise ParticipantError(f"participant ID must be text, got {type(text).__name__}")
    if text == "":
        raise ParticipantError("participant ID is empty (use ASCII letters, digits, '-' and '_', e.g. P01)")
    if len(text) > MAX_ID_LENGTH:
        raise ParticipantError(f"participant ID is {len(text)} characters long (at most {MAX_ID_LENGTH})")
    if _ID_PATTERN.fullmatch(text) is None:
        bad = next(ch for ch in text if not (ch.isascii() and (ch.isalnum() or ch in "-_")))
        raise ParticipantError(
            f"participant ID {text!r} contains {bad!r}; only ASCII letters, digits, '-' and '_' are allowed (e.g. P01)"
        )
    return text
