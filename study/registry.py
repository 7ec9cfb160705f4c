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

Every file and folder below ``DATA`` is opened without following a link
(``evorobogami.files.open_in_folder``): a link there is refused by name, so
nothing is read from or written to a place outside the data folder.
"""

from __future__ import annotations

import fcntl
import os
import stat
from collections.abc import Iterable
from pathlib import Path

from evorobogami.files import fsync_dir, read_user_bytes, refuse_links
from evorobogami.study.errors import StudyError
from evorobogami.study.events import Registered, SessionStart
from evorobogami.study.lock import open_lock_file
from evorobogami.study.log import EVENTS_FILE, MAX_LOG_BYTES, CaptureLog, read_log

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


def ensure_dir(path: Path, *, root: Path | None = None) -> None:
    """mkdir -p, fsyncing each parent that gained an entry; errors become StudyError.

    ``root``: the data folder ``path`` lies in; a link below it (``participants`` or a participant's folder
    made a link) is refused, not followed.
    """
    if root is not None:
        refuse_links(path, root=root, what="the data folder's content", error=StudyError)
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


def check_data_folder(data_dir: Path, participant_id: str) -> None:
    """Refuse, before anything is created, a data folder where a session for this participant would meet a link
    (the registry, its lock, the errors log, ``participants``, the participant's folder, log or lock) or a
    folder where a lock file belongs; StudyError names the path. The opens themselves refuse links again.
    """
    data_dir = Path(data_dir)
    folder = participant_dir(data_dir, participant_id)
    paths = (data_dir / REGISTRY_FILE, data_dir / REGISTRY_LOCK, data_dir / ERRORS_LOG,
             folder / EVENTS_FILE, folder / SESSION_LOCK)
    for path in paths:
        refuse_links(path, root=data_dir, what="the data folder's content", error=StudyError)
    for lock in (data_dir / REGISTRY_LOCK, folder / SESSION_LOCK):
        _refuse_not_a_file(lock, "lock file")
    # A folder, FIFO or device where a log belongs: refused here, before a session opens (a FIFO would be
    # waited on, and a replay would wait for a screen that never comes).
    for path, what in ((data_dir / REGISTRY_FILE, "registry"), (data_dir / ERRORS_LOG, "errors log"),
                       (folder / EVENTS_FILE, "capture log")):
        _refuse_not_a_file(path, what)


def _refuse_not_a_file(path: Path, what: str) -> None:
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise StudyError(f"cannot read {what} {path}: {exc.strerror or exc}") from exc
    if stat.S_ISDIR(mode):
        raise StudyError(f"{what} {path} is a folder, not a file (remove it)")
    if not stat.S_ISREG(mode):
        kind = "a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "not a regular file"
        raise StudyError(f"{what} {path} is {kind}, not a file (remove it)")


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
    lock_fd = open_lock_file(data_dir / REGISTRY_LOCK, os.O_RDWR | os.O_CREAT, root=data_dir)
    try:
        fcntl.flock(lock_fd, fcntl.LOCK_EX)
        contents = read_log(registry, root=data_dir, what="registry")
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
            floor = max(_line_count(registry, data_dir), max(numbers.values(), default=0))
            new.append(Registered(participant=participant_id, number=floor + 1))
        if recovered or new:
            log = CaptureLog.open(registry, root=data_dir)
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
        for _line, event in read_log(events_path(data_dir, other), root=data_dir).events:
            if isinstance(event, SessionStart) and not event.resumed and event.participant_number is not None:
                found[other] = event.participant_number
                break
    return found


def _line_count(path: Path, data_dir: Path) -> int:
    if not os.path.lexists(path):
        return 0
    data = read_user_bytes(path, what="participant registry", max_bytes=MAX_LOG_BYTES, error=StudyError,
                           root=data_dir)
    return sum(1 for line in data.split(b"\n") if line.strip())


def list_participants(data_dir: Path) -> list[str]:
    """IDs with a capture log in this data folder, sorted.

    Anything named like a log counts (a FIFO, a folder or a link in its place
    too), so that reading it says what is wrong instead of the participant
    vanishing. A link in ``participants``' place is refused (StudyError).
    """
    folder = participants_dir(data_dir)
    refuse_links(folder, root=data_dir, what="the data folder's content", error=StudyError)
    if not os.path.lexists(folder):
        return []  # a study nobody has joined yet
    if not folder.is_dir():  # a file in its place would read as "no participants": say what it is
        raise StudyError(f"{folder} is a file, not the participants' folder (move it away)")
    return sorted(p.name for p in folder.iterdir() if os.path.lexists(p / EVENTS_FILE))
