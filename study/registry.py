"""The data folder's layout, and participant numbers in order of first registration.

Layout of a data folder::

    DATA/registry.jsonl                      one "registered" event per participant: id and number
    DATA/registry.lock                       flock held for a moment while a number is handed out
    DATA/participants/<id>/events.jsonl      that participant's capture log (study.log)
    DATA/participants/<id>/session.lock      flock held while a session process has them open

Numbers start at 1 and are never reused; a participant registered twice
(a crash between registering and the first log line) keeps the first number.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from evorobogami.study.errors import StudyError
from evorobogami.study.log import EVENTS_FILE, CaptureLog, fsync_dir, read_events

REGISTRY_FILE = "registry.jsonl"
REGISTRY_LOCK = "registry.lock"
PARTICIPANTS_DIR = "participants"
SESSION_LOCK = "session.lock"


def participants_dir(data_dir: Path) -> Path:
    return Path(data_dir) / PARTICIPANTS_DIR


def participant_dir(data_dir: Path, participant_id: str) -> Path:
    return participants_dir(data_dir) / participant_id


def events_path(data_dir: Path, participant_id: str) -> Path:
    return participant_dir(data_dir, participant_id) / EVENTS_FILE


def ensure_dir(path: Path) -> None:
    """mkdir -p, fsyncing each parent that gained an entry; errors become StudyError."""
    missing = []
    probe = path
    while not probe.exists():
        missing.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise StudyError(f"data folder {probe} is a file, not a folder")
    for folder in reversed(missing):
        try:
            folder.mkdir(exist_ok=True)
        except OSError as exc:
            raise StudyError(f"cannot create data folder {folder}: {exc.strerror or exc}") from exc
        fsync_dir(folder.parent)


def register_participant(data_dir: Path, participant_id: str) -> int:
    """This participant's number (1-based, order of first registration); registers them if new."""
    data_dir = Path(data_dir)
    ensure_dir(data_dir)
    lock_fd = os.open(data_dir / REGISTRY_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(lock_fd, fcntl.LOCK_EX)
        events, _warnings = read_events(data_dir / REGISTRY_FILE)
        numbers = {e.get("participant"): e.get("number") for e in events if e["event"] == "registered"}
        known = numbers.get(participant_id)
        if isinstance(known, int):
            return known
        taken = [n for n in numbers.values() if isinstance(n, int)]
        number = max(taken, default=0) + 1
        log = CaptureLog.open(data_dir / REGISTRY_FILE)
        try:
            log.append("registered", participant=participant_id, number=number)
        finally:
            log.close()
        return number
    finally:
        os.close(lock_fd)


def list_participants(data_dir: Path) -> list[str]:
    """IDs with a capture log in this data folder, sorted."""
    folder = participants_dir(data_dir)
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if (p / EVENTS_FILE).is_file())
