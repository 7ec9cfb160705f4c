"""A read-only view of a running study: where each participant is, for the experimenter's monitor (no UI).

``StudyMonitor(data_dir).poll()`` returns one ``ParticipantStatus`` per
participant log in the data folder. It only reads: the capture logs (typed events through ``study.log.read_log``),
``registry.jsonl``, the data folder's ``errors.log`` if there is one (entries
attributed by their ``--- TIME participant ID`` header), the session lock
files' holder records and ``/proc/locks``. It takes no lock and writes nothing, so a
participant's process is never blocked or changed by it. Each log is followed
(``study.log.LogFollower``): a poll parses only the lines appended since the
last one, a block at a time, so a log of 100,000 events is read once and in
bounded memory; a log replaced or cut shorter is read again from its start.

Connected: a session process holds an exclusive ``flock`` on the participant's
``session.lock`` for as long as it has them open, and writes its pid, host and
start time into that file (``study.lock``). The monitor must not try the lock
(even a shared, non-blocking attempt is a lock for a moment, and
``study.lock.holder`` makes one), so it reads the record
(``study.lock.recorded_holder``, no flock) and checks that the pid is alive on
this host, and confirms in the kernel's table that the flock is held:
``/proc/locks`` lists every held ``FLOCK`` with its owner's pid and the
file's device and inode, matched against ``stat(session.lock)``; a record left
by a killed process, or a reused pid, fails that check
(``connection_check = "lock file pid + /proc/locks"``). Without a record (a
log from before the lock file recorded its holder) ``/proc/locks`` alone
answers (``"/proc/locks"``); without ``/proc/locks`` (not Linux) the record
alone (``"lock file pid"``), or else the pid the last ``session_start`` event
recorded, alive on this host with no ``session_close`` after it
(``"session_start pid"``).
"""

from __future__ import annotations

import enum
import math
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from evorobogami.files import read_user_bytes
from evorobogami.study.errors import StudyError
from evorobogami.study.events import (
    PRACTICE_ENVIRONMENT,
    Consent,
    EnvironmentStart,
    Event,
    PracticeStart,
    Registered,
    SessionClose,
    SessionEnd,
    SessionStart,
    SimulationRecord,
    Stage,
)
from evorobogami.study.lock import recorded_holder
from evorobogami.study.log import (
    MAX_LOG_BYTES,
    LogFollower,
    iso_to_epoch,
    numbered_lines,
    read_log,
    truncated_warning,
    typed_events,
)
from evorobogami.study.registry import (
    ERRORS_LOG,
    REGISTRY_FILE,
    SESSION_LOCK,
    events_path,
    list_participants,
    participant_dir,
)

PROC_LOCKS = Path("/proc/locks")


class MonitorStage(enum.StrEnum):
    """Where a participant is, as the monitor tells it: the protocol's ``Stage`` from the tutorial on, with the two
    steps before it (a session opened, consent not given yet). A task's environment is ``ParticipantStatus``'s
    ``environment``; ``ParticipantStatus.stage_label`` names a task stage by it ("ground", ...), as the table does."""

    NOT_STARTED = "not started"
    CONSENT = "consent"
    TUTORIAL = Stage.TUTORIAL.value
    PRACTICE = Stage.PRACTICE.value
    TASK = Stage.TASK.value
    FINISHED = Stage.FINISHED.value


ConnectionCheck = Literal["lock file pid + /proc/locks", "lock file pid", "/proc/locks", "session_start pid"]
"""How ``connected`` was decided, best first (see the module docstring)."""


@dataclass(frozen=True, kw_only=True)
class Connection:
    """Whether a session process holds the participant now: its ``pid`` and ``since`` (ISO 8601) where known."""

    connected: bool
    pid: int | None
    since: str | None
    check: ConnectionCheck


@dataclass(frozen=True)
class ParticipantStatus:
    """One participant as the logs show them now.

    ``environment`` is the environment of the current stage (the last task
    environment once finished, None before practice); ``simulations`` and the
    fitness values (metres, None: none yet or failed) are for that
    environment; ``budget`` is None where it is unlimited (practice) or not
    known. ``stage_seconds`` counts from the event that began the stage.
    In ``to_json`` (``monitor --json``) ``stage`` is ``stage_label``.
    """

    participant: str
    number: int | None
    environment_order: tuple[str, ...]
    synthetic: bool
    stage: MonitorStage
    environment: str | None
    simulations: int
    budget: int | None
    last_fitness: float | None
    best_fitness: float | None
    stage_started_at: str | None
    stage_seconds: float | None
    last_event_at: str | None
    connected: bool
    pid: int | None
    connected_since: str | None  # when the session process took the lock (from the lock file), if known
    connection_check: ConnectionCheck
    failed_evaluations: int
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def stage_label(self) -> str:
        """The stage in a word: a task stage by its environment ("ground"), any other by its name ("tutorial")."""
        return self.environment if self.stage is MonitorStage.TASK and self.environment else self.stage.value

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["stage"] = self.stage_label
        data["environment_order"] = list(self.environment_order)
        data["warnings"] = list(self.warnings)
        for key in ("last_fitness", "best_fitness", "stage_seconds"):
            value = data[key]
            data[key] = value if value is None or math.isfinite(value) else None
        return data


@dataclass
class _Progress:
    """What the events say, folded in order (independent of the clock and of the lock)."""

    number: int | None = None
    order: tuple[str, ...] = ()
    synthetic: bool = False
    stage: MonitorStage = MonitorStage.NOT_STARTED
    environment: str | None = None
    stage_started_at: str | None = None
    last_event_at: str | None = None
    budgets: dict[str, int] = field(default_factory=dict)
    fitness: dict[str, list[float | None]] = field(default_factory=dict)
    failed: list[str] = field(default_factory=list)
    session_pid: int | None = None
    session_host: str | None = None
    closed_after_start: bool = False
    warnings: list[str] = field(default_factory=list)


def fold_events(events: list[Event]) -> _Progress:
    """The participant's progress from their typed events (``study.log.read_log``), oldest first."""
    progress = _Progress()
    for event in events:
        _apply(progress, event)
    return progress


def _apply(progress: _Progress, event: Event) -> None:
    stamp = event.time
    progress.last_event_at = stamp
    if isinstance(event, SessionStart):
        if event.environment_order is not None and not progress.order:
            progress.order = event.environment_order
            progress.number = event.participant_number
            progress.synthetic = event.synthetic
        if progress.stage is MonitorStage.NOT_STARTED:
            progress.stage, progress.stage_started_at = MonitorStage.CONSENT, stamp
        progress.session_pid, progress.session_host = event.pid, event.host
        progress.closed_after_start = False
    elif isinstance(event, SessionClose):
        progress.closed_after_start = True
    elif isinstance(event, Consent):
        progress.stage, progress.stage_started_at = MonitorStage.TUTORIAL, stamp
    elif isinstance(event, PracticeStart):
        progress.stage, progress.stage_started_at = MonitorStage.PRACTICE, stamp
        progress.environment = PRACTICE_ENVIRONMENT
    elif isinstance(event, EnvironmentStart):
        progress.budgets[event.environment] = event.budget
        progress.stage, progress.stage_started_at = MonitorStage.TASK, stamp
        progress.environment = event.environment
    elif isinstance(event, SimulationRecord):
        if event.fitness is None or event.result.failed:
            progress.failed.append(f"{event.environment} v{event.version}")
        progress.fitness.setdefault(event.environment, []).append(event.fitness)
    elif isinstance(event, SessionEnd):
        progress.stage, progress.stage_started_at = MonitorStage.FINISHED, stamp


# ---------------------------------------------------------------- the lock, without taking it


def held_flocks(proc_locks: Path | None = None) -> dict[tuple[int, int, int], int] | None:
    """Every FLOCK held now, (major, minor, inode) -> owner pid; None where ``/proc/locks`` cannot be read."""
    proc_locks = PROC_LOCKS if proc_locks is None else proc_locks
    try:
        text = proc_locks.read_text(encoding="ascii", errors="replace")
    except OSError:
        return None
    held: dict[tuple[int, int, int], int] = {}
    for row in text.splitlines():
        parts = row.split()
        # "3: FLOCK  ADVISORY  WRITE 28846 fe:00:2146756 0 EOF"; a waiter's row reads "3: -> FLOCK ...".
        if len(parts) < 6 or parts[1] != "FLOCK":
            continue
        try:
            pid = int(parts[4])
            major, minor, inode = parts[5].split(":")
            held[(int(major, 16), int(minor, 16), int(inode))] = pid
        except ValueError:
            continue
    return held


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # it exists, owned by someone else
    return True


def _flock_holder(lock_path: Path, held: dict[tuple[int, int, int], int]) -> int | None:
    try:
        info = lock_path.lstat()  # a link's target is not the participant's lock
    except FileNotFoundError:
        return None
    return held.get((os.major(info.st_dev), os.minor(info.st_dev), info.st_ino))


def _connection(
    lock_path: Path, progress: _Progress, held: dict[tuple[int, int, int], int] | None, root: Path,
) -> Connection:
    """Whether the participant is connected, and how that was checked; see the module docstring."""
    record = recorded_holder(lock_path, root=root)
    if record is not None and record.pid is not None:
        alive = record.alive()
        since = record.since.isoformat() if record.since else None
        check: ConnectionCheck = "lock file pid"
        if held is not None:
            # The record outlives a kill -9 and a pid can be reused: the kernel's table confirms the flock.
            alive = alive and _flock_holder(lock_path, held) is not None
            check = "lock file pid + /proc/locks"
        return Connection(connected=alive, pid=record.pid if alive else None, since=since if alive else None,
                          check=check)
    if held is not None:
        pid = _flock_holder(lock_path, held)
        return Connection(connected=pid is not None, pid=pid, since=None, check="/proc/locks")
    pid = progress.session_pid
    same_host = progress.session_host in (None, socket.gethostname())
    alive = pid is not None and same_host and not progress.closed_after_start and _pid_alive(pid)
    return Connection(connected=alive, pid=pid if alive else None, since=None, check="session_start pid")


# ---------------------------------------------------------------- the monitor


@dataclass(frozen=True)
class ErrorEntry:
    """One entry of ``errors.log``: the study app writes ``--- TIME participant ID`` then the traceback."""

    time: str
    participant: str | None
    last_line: str


def read_errors_log(path: Path, *, root: Path | None = None) -> list[ErrorEntry]:
    """The entries of an ``errors.log`` (none if there is no such file, or it cannot be read: a link is not read)."""
    if not os.path.lexists(path):
        return []
    try:
        text = read_user_bytes(path, what="errors log", max_bytes=MAX_LOG_BYTES, error=StudyError,
                               root=root).decode("utf-8", errors="replace")
    except StudyError:
        return []
    entries: list[ErrorEntry] = []
    header: list[str] | None = None
    body: list[str] = []

    def close() -> None:
        if header is not None:
            last = next((line.strip() for line in reversed(body) if line.strip()), "")
            who = header[2] if len(header) > 2 and header[1] == "participant" and header[2] != "(none" else None
            entries.append(ErrorEntry(time=header[0], participant=who, last_line=last[:160]))

    for line in text.splitlines():
        if line.startswith("--- "):
            close()
            header, body = line[4:].split(), []
        else:
            body.append(line)
    close()
    return entries


def _errors_warnings(entries: list[ErrorEntry], participant: str) -> list[str]:
    mine = [entry for entry in entries if entry.participant == participant]
    if not mine:
        return []
    last = mine[-1]
    return [f"{len(mine)} errors in {ERRORS_LOG}, the last at {last.time}: {last.last_line}"]


@dataclass
class _Followed:
    """One participant's log as the monitor follows it: where it stopped, and the progress folded so far."""

    follower: LogFollower
    progress: _Progress = field(default_factory=_Progress)
    damaged: list[str] = field(default_factory=list)
    failed: bool = False

    def reset(self) -> None:
        self.progress, self.damaged, self.failed = _Progress(), [], False


class StudyMonitor:
    """Polls a data folder (read-only); call ``poll()`` as often as you like (about once a second)."""

    def __init__(self, data_dir: str | Path) -> None:
        self.data_dir = Path(data_dir)
        if not self.data_dir.is_dir():
            raise StudyError(f"data folder {self.data_dir} does not exist (or is not a folder)")
        self._followed: dict[str, _Followed] = {}
        self.unattributed_errors = 0  # errors.log entries from before a participant ID was known
        self.free_bytes: int | None = None  # space left on the data folder's disk at the last poll

    def _progress(self, participant: str) -> tuple[_Progress, list[str]]:
        """The participant's progress, folded from the lines appended since the last poll only (a log of
        100,000 events is read once, a block at a time; each poll after that reads what was added)."""
        path = events_path(self.data_dir, participant)
        if not os.path.lexists(path):
            self._followed.pop(participant, None)
            return _Progress(), []
        followed = self._followed.get(participant)
        if followed is None:
            followed = self._followed[participant] = _Followed(LogFollower(path, root=self.data_dir))
        try:
            lines = followed.follower.read_new()
            if followed.follower.restarted or followed.failed:  # replaced or cut shorter: fold it again
                followed.reset()
            for _line, event in typed_events(numbered_lines(lines, path, followed.damaged), path=path,
                                             what="capture log", warnings=followed.damaged):
                _apply(followed.progress, event)
        except StudyError as exc:  # a newer log format (or an unreadable file): say so, read nothing
            followed.follower = LogFollower(path, root=self.data_dir)
            followed.reset()
            followed.failed = True
            return _Progress(warnings=[str(exc).replace(str(path), path.name)]), []
        truncated = truncated_warning(followed.follower)
        damaged = [line.replace(str(path), path.name) for line in followed.damaged]
        if truncated is not None:
            damaged.append(truncated.replace(str(path), path.name))
        return followed.progress, damaged

    def _registry_numbers(self) -> dict[str, int]:
        try:
            contents = read_log(self.data_dir / REGISTRY_FILE, root=self.data_dir, what="registry")
        except StudyError:
            return {}
        return {e.participant: e.number for _line, e in contents.events if isinstance(e, Registered)}

    def poll(self, now: float | None = None) -> list[ParticipantStatus]:
        """Every participant with a log, ordered by participant number then ID."""
        now = time.time() if now is None else now
        held = held_flocks()
        numbers = self._registry_numbers()
        errors = read_errors_log(self.data_dir / ERRORS_LOG, root=self.data_dir)
        self.free_bytes = _free_bytes(self.data_dir)
        self.unattributed_errors = sum(entry.participant is None for entry in errors)
        statuses = []
        for participant in list_participants(self.data_dir):
            progress, damaged = self._progress(participant)
            connection = _connection(
                participant_dir(self.data_dir, participant) / SESSION_LOCK, progress, held, self.data_dir
            )
            statuses.append(_status(participant, progress, damaged, numbers, connection, now,
                                    _errors_warnings(errors, participant)))
        statuses.sort(key=lambda s: (s.number is None, s.number or 0, s.participant))
        return statuses


# Below this the next capture-log lines may not fit: the experimenter is told (a full disk cannot log its own error).
LOW_DISK_BYTES = 16 * 1024 * 1024


def _free_bytes(folder: Path) -> int | None:
    try:
        info = os.statvfs(folder)
    except OSError:
        return None
    return info.f_bavail * info.f_frsize


def disk_warning(free_bytes: int | None, data_dir: Path) -> str | None:
    """A line for the experimenter when the data folder's disk is (nearly) full, else None."""
    if free_bytes is None or free_bytes >= LOW_DISK_BYTES:
        return None
    return (f"the disk of {data_dir} has {free_bytes // 1024} KB free: participants' steps may not be saved "
            "(free some space; they can resume)")


def _status(
    participant: str, progress: _Progress, damaged: list[str], numbers: dict[str, int],
    connection: Connection, now: float, errors: list[str],
) -> ParticipantStatus:
    env = progress.environment
    values = progress.fitness.get(env, []) if env else []
    finite = [v for v in values if v is not None]
    warnings = list(damaged) + progress.warnings
    if progress.failed:
        warnings.append(f"{len(progress.failed)} failed evaluations ({', '.join(progress.failed[:4])}"
                        f"{', ...' if len(progress.failed) > 4 else ''})")
    warnings += errors
    started = progress.stage_started_at
    return ParticipantStatus(
        participant=participant,
        number=progress.number if progress.number is not None else numbers.get(participant),
        environment_order=progress.order,
        synthetic=progress.synthetic,
        stage=progress.stage,
        environment=env,
        simulations=len(values),
        budget=None if env == PRACTICE_ENVIRONMENT else progress.budgets.get(env or ""),
        last_fitness=values[-1] if values else None,
        best_fitness=max(finite) if finite else None,
        stage_started_at=started,
        stage_seconds=max(now - iso_to_epoch(started), 0.0) if started else None,
        last_event_at=progress.last_event_at,
        connected=connection.connected,
        pid=connection.pid,
        connected_since=connection.since,
        connection_check=connection.check,
        failed_evaluations=len(progress.failed),
        warnings=tuple(warnings),
    )
