"""The data folder's layout, and participant numbers in order of first registration.

Layout of a data folder::

    DATA/registry.jsonl                      one "registered" event per participant: id and number
    DATA/registry.lock                       flock held for a moment while a number is handed out
    DATA/participants/<id>/events.jsonl      that participant's capture log (study.log)
    DATA/participants/<id>/session.lock      flock held while a session process has them open

Numbers start at 1 and are never reused; a participant registered twice
(a crash between registering and the first log line) keeps the first number.
A registry that was deleted or damaged is completed from the participants'
logs (their first ``session_start`` records the number) before a new number
is handed out.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterable
from pathlib import Path

from evorobogami.files import fsync_dir
from evorobogami.study.errors import StudyError
from evorobogami.study.events import Registered, SessionStart
from evorobogami.study.log import EVENTS_FILE, CaptureLog, read_log

REGISTRY_FILE = "registry.jsonl"
REGISTRY_LOCK = "registry.lock"
PARTICIPANTS_DIR = "participants"
SESSION_LOCK = "session.lock"
ERRORS_LOG = "errors.log"  # the study app appends unexpected errors here; the monitor reads them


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
    """This participant's number (1-based, order of first registration); registers them if new.

    A number is never handed out twice, even when registry.jsonl was deleted or has damaged lines: the
    numbers already recorded in participants' first ``session_start`` events are added back to the
    registry (as ``"rebuilt": true`` lines, appended), and a new number is above every number known and
    above the registry's line count (a damaged line may have held any number up to it).
    """
    data_dir = Path(data_dir)
    ensure_dir(data_dir)
    registry = data_dir / REGISTRY_FILE
    lock_fd = os.open(data_dir / REGISTRY_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(lock_fd, fcntl.LOCK_EX)
        contents = read_log(registry)
        numbers: dict[str, int] = {}
        for _line, event in contents.events:
            if isinstance(event, Registered):
                numbers.setdefault(event.participant, event.number)
        recovered = [
            Registered(participant=other, number=number, rebuilt=True)
            for other, number in _numbers_in_logs(data_dir, skip=numbers.keys()).items()
        ]
        for event in recovered:
            numbers[event.participant] = event.number
        new: list[Registered] = []
        if participant_id not in numbers:
            floor = max(_line_count(registry), max(numbers.values(), default=0))
            new.append(Registered(participant=participant_id, number=floor + 1))
        if recovered or new:
            log = CaptureLog.open(registry)
            try:
                log.append_many([*recovered, *new])
            finally:
                log.close()
        return numbers[participant_id] if participant_id in numbers else new[0].number
    finally:
        os.close(lock_fd)


def _numbers_in_logs(data_dir: Path, *, skip: Iterable[str]) -> dict[str, int]:
    """Participant numbers recorded in the first ``session_start`` of each log not in ``skip``."""
    skipped = set(skip)
    found: dict[str, int] = {}
    for other in list_participants(data_dir):
        if other in skipped:
            continue
        for _line, event in read_log(events_path(data_dir, other)).events:
            if isinstance(event, SessionStart) and not event.resumed and event.participant_number is not None:
                found[other] = event.participant_number
                break
    return found


def _line_count(path: Path) -> int:
    try:
        return sum(1 for line in path.read_bytes().split(b"\n") if line.strip())
    except FileNotFoundError:
        return 0
    except OSError as exc:
        raise StudyError(f"cannot read participant registry {path}: {exc.strerror or exc}") from exc


def list_participants(data_dir: Path) -> list[str]:
    """IDs with a capture log in this data folder, sorted.

    Anything named like a log counts (a FIFO or a folder in its place too), so
    that reading it says what is wrong instead of the participant vanishing.
    """
    folder = participants_dir(data_dir)
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if (p / EVENTS_FILE).exists())
