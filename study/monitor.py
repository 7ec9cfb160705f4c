"""A read-only view of a running study: where each participant is, for the experimenter's monitor (no UI).

``StudyMonitor(data_dir).poll()`` returns one ``ParticipantStatus`` per
participant log in the data folder. It only reads: the capture logs (through
``study.log.read_numbered_events``), ``registry.jsonl``, ``errors.log`` if
there is one, and ``/proc/locks``. It takes no lock and writes nothing, so a
participant's process is never blocked or changed by it; a log whose size and
modification time did not change since the last poll is not read again.

Connected: a session process holds an exclusive ``flock`` on the participant's
``session.lock`` for as long as it has them open. The monitor must not try to
take that lock (even a shared, non-blocking attempt is a lock for a moment), so
it looks the lock up in the kernel's table instead: ``/proc/locks`` lists every
held ``FLOCK`` with its owner's pid and the file's device and inode, which are
matched against ``stat(session.lock)`` (``connection_check = "/proc/locks"``).
Where ``/proc/locks`` cannot be read, the pid that the last ``session_start``
event recorded is checked instead: alive on this host and no ``session_close``
after it (``connection_check = "session_start pid"``; pid reuse could fool it,
which is why it is only the fallback).
"""

from __future__ import annotations

import math
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from evorobogami.study.errors import StudyError
from evorobogami.study.log import iso_to_epoch, read_events, read_numbered_events
from evorobogami.study.protocol import PRACTICE_ENVIRONMENT
from evorobogami.study.registry import REGISTRY_FILE, SESSION_LOCK, events_path, list_participants, participant_dir

ERRORS_LOG = "errors.log"
PROC_LOCKS = Path("/proc/locks")

# Stages as the monitor names them; a task environment is named by itself ("ground", ...).
NOT_STARTED, CONSENT, TUTORIAL, FINISHED = "not started", "consent", "tutorial", "finished"


@dataclass(frozen=True)
class ParticipantStatus:
    """One participant as the logs show them now.

    ``environment`` is the environment of the current stage (the last task
    environment once finished, None before practice); ``simulations`` and the
    fitness values (metres, None: none yet or failed) are for that
    environment; ``budget`` is None where it is unlimited (practice) or not
    known. ``stage_seconds`` counts from the event that began the stage.
    """

    participant: str
    number: int | None
    environment_order: tuple[str, ...]
    synthetic: bool
    stage: str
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
    connection_check: str
    failed_evaluations: int
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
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
    stage: str = NOT_STARTED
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


def fold_events(numbered: list[tuple[int, dict[str, Any]]], path: Path) -> _Progress:
    """The participant's progress from their numbered events (see ``read_numbered_events``)."""
    progress = _Progress()
    for line, event in numbered:
        try:
            _apply(progress, event)
        except (KeyError, TypeError, ValueError) as exc:
            problem = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
            progress.warnings.append(f"{path.name} line {line} ({event.get('event')} event): {problem}")
    return progress


def _apply(progress: _Progress, event: dict[str, Any]) -> None:
    kind, stamp = event["event"], str(event["time"])
    progress.last_event_at = stamp
    if kind == "session_start":
        if "environment_order" in event and not progress.order:
            progress.order = tuple(str(env) for env in event["environment_order"])
            progress.number = int(event["participant_number"])
            progress.synthetic = bool(event.get("synthetic", False))
        if progress.stage == NOT_STARTED:
            progress.stage, progress.stage_started_at = CONSENT, stamp
        pid = event.get("pid")
        progress.session_pid = pid if isinstance(pid, int) and not isinstance(pid, bool) else None
        progress.session_host = event.get("host") if isinstance(event.get("host"), str) else None
        progress.closed_after_start = False
    elif kind == "session_close":
        progress.closed_after_start = True
    elif kind == "consent":
        progress.stage, progress.stage_started_at = TUTORIAL, stamp
    elif kind == "practice_start":
        progress.stage, progress.stage_started_at = PRACTICE_ENVIRONMENT, stamp
        progress.environment = PRACTICE_ENVIRONMENT
    elif kind == "environment_start":
        env = str(event["environment"])
        progress.budgets[env] = int(event["budget"])
        progress.stage, progress.stage_started_at, progress.environment = env, stamp, env
    elif kind == "simulation":
        env = str(event["environment"])
        result = event["result"]
        value = result.get("fitness")
        finite = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        fitness = float(value) if finite else None
        if fitness is None or result.get("failed"):
            progress.failed.append(f"{env} v{event.get('version', '?')}")
        progress.fitness.setdefault(env, []).append(fitness)
    elif kind == "session_end":
        progress.stage, progress.stage_started_at = FINISHED, stamp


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


def _connection(
    lock_path: Path, progress: _Progress, held: dict[tuple[int, int, int], int] | None
) -> tuple[bool, int | None, str]:
    if held is not None:
        try:
            info = lock_path.stat()
        except FileNotFoundError:
            return False, None, "/proc/locks"
        pid = held.get((os.major(info.st_dev), os.minor(info.st_dev), info.st_ino))
        return pid is not None, pid, "/proc/locks"
    pid = progress.session_pid
    same_host = progress.session_host in (None, socket.gethostname())
    alive = pid is not None and same_host and not progress.closed_after_start and _pid_alive(pid)
    return alive, pid if alive else None, "session_start pid"


# ---------------------------------------------------------------- the monitor


def _errors_log_warnings(data_dir: Path, participant: str) -> list[str]:
    """errors.log lines that name this participant, in the data folder and in their own folder."""
    found = []
    for path, own in ((participant_dir(data_dir, participant) / ERRORS_LOG, True), (data_dir / ERRORS_LOG, False)):
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        lines = [line for line in text.splitlines() if line.strip() and (own or participant in line)]
        if lines:
            found.append(f"{len(lines)} lines in {path.relative_to(data_dir)}; last: {lines[-1].strip()[:120]}")
    return found


class StudyMonitor:
    """Polls a data folder (read-only); call ``poll()`` as often as you like (about once a second)."""

    def __init__(self, data_dir: str | Path) -> None:
        self.data_dir = Path(data_dir)
        if not self.data_dir.is_dir():
            raise StudyError(f"data folder {self.data_dir} does not exist (or is not a folder)")
        self._cache: dict[str, tuple[tuple[int, int], _Progress, list[str]]] = {}

    def _progress(self, participant: str) -> tuple[_Progress, list[str]]:
        path = events_path(self.data_dir, participant)
        try:
            info = path.stat()
        except FileNotFoundError:
            return _Progress(), []
        key = (info.st_size, info.st_mtime_ns)
        cached = self._cache.get(participant)
        if cached is not None and cached[0] == key:
            return cached[1], cached[2]
        numbered, bad_lines = read_numbered_events(path)
        progress = fold_events(numbered, path)
        damaged = [line.replace(str(path), path.name) for line in bad_lines]
        self._cache[participant] = (key, progress, damaged)
        return progress, damaged

    def _registry_numbers(self) -> dict[str, int]:
        events, _warnings = read_events(self.data_dir / REGISTRY_FILE)
        return {str(e.get("participant")): e["number"] for e in events
                if e["event"] == "registered" and isinstance(e.get("number"), int)}

    def poll(self, now: float | None = None) -> list[ParticipantStatus]:
        """Every participant with a log, ordered by participant number then ID."""
        now = time.time() if now is None else now
        held = held_flocks()
        numbers = self._registry_numbers()
        statuses = []
        for participant in list_participants(self.data_dir):
            progress, damaged = self._progress(participant)
            connected, pid, check = _connection(
                participant_dir(self.data_dir, participant) / SESSION_LOCK, progress, held
            )
            statuses.append(_status(participant, progress, damaged, numbers, connected, pid, check, now,
                                    _errors_log_warnings(self.data_dir, participant)))
        statuses.sort(key=lambda s: (s.number is None, s.number or 0, s.participant))
        return statuses


def _status(
    participant: str, progress: _Progress, damaged: list[str], numbers: dict[str, int], connected: bool,
    pid: int | None, check: str, now: float, errors: list[str],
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
        connected=connected,
        pid=pid,
        connection_check=check,
        failed_evaluations=len(progress.failed),
        warnings=tuple(warnings),
    )
