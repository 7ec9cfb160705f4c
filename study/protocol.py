"""The participant protocol as a state machine over the capture log (no UI).

Stages: WELCOME (ID and consent) -> TUTORIAL (a sample design) -> PRACTICE
(unlimited simulations on the practice environment; skipped when the config
turns practice off) -> TASK (each environment of the participant's order in
turn, from the neutral robot, with a budget of simulations) -> FINISHED.

Every state change is an event appended to the participant's capture log
before the session's state changes, and the state is rebuilt on open by
applying the same events in the same code (``_apply``), so a resumed session
is exactly where the last completed event left it: the same environment order,
budget and current design. Design edits are flushed but not fsynced (they are
cheap to redo; a kill -9 keeps them, a power cut may not); every other event
is fsynced before the call returns.
"""

from __future__ import annotations

import contextlib
import enum
import fcntl
import json
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any

from evorobogami.sim.design import (
    Design,
    design_from_dict,
    design_to_dict,
    design_to_genome,
    load_design,
    neutral_design,
)
from evorobogami.sim.errors import DesignError
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ProtocolError, SessionLockedError, StudyCompleteError, StudyError
from evorobogami.study.log import CaptureLog, iso_to_epoch, json_ready, read_numbered_events
from evorobogami.study.order import environment_order
from evorobogami.study.participant import validate_participant_id
from evorobogami.study.registry import SESSION_LOCK, ensure_dir, events_path, participant_dir, register_participant

from evorobogami import data_file

PRACTICE_ENVIRONMENT = "practice"
TUTORIAL_DESIGN_PATH = data_file("designs", "tutorial.json")


class Stage(enum.Enum):
    WELCOME = "welcome"
    TUTORIAL = "tutorial"
    PRACTICE = "practice"
    TASK = "task"
    FINISHED = "finished"


@dataclass
class SimulationRecord:
    """One saved simulation: version counts from 0 within its environment (practice included)."""

    environment: str
    version: int
    design: Design
    genome: list[float]
    result: dict[str, Any]
    started_at: str
    finished_at: str

    @property
    def fitness(self) -> float | None:
        """Fitness in metres; None for a failed evaluation."""
        value = self.result.get("fitness")
        return float(value) if isinstance(value, int | float) else None


@dataclass
class _State:
    stage: Stage = Stage.WELCOME
    environment_order: tuple[str, ...] | None = None
    participant_number: int | None = None
    synthetic: bool = False
    environment_index: int = 0
    environment_open: bool = False
    current_environment: str | None = None
    current_design: Design | None = None
    budgets: dict[str, int] = field(default_factory=dict)
    history: dict[str, list[SimulationRecord]] = field(default_factory=dict)
    practice_started_at: float | None = None


class StudySession:
    """One participant's progress through the study, backed by their capture log.

    Open with ``StudySession.open(config, participant_id)``; the session holds
    an exclusive lock on the participant until ``close()`` (or the process
    ends). Problems found in the log are in ``warnings``.
    """

    def __init__(self, config: StudyConfig, participant_id: str, lock_fd: int) -> None:
        self.config = config
        self.participant_id = participant_id
        self.warnings: list[str] = []
        self._lock_fd: int | None = lock_fd
        self._log: CaptureLog | None = None
        self._state = _State()
        self._tutorial_design = load_design(TUTORIAL_DESIGN_PATH)
        self._mutex = threading.RLock()

    # ------------------------------------------------------------ opening

    @classmethod
    def open(cls, config: StudyConfig, participant_id: str, *, synthetic: bool = False) -> StudySession:
        """Create or resume a participant's session; ``synthetic`` marks a scripted, non-human participant.

        Raises SessionLockedError if another process has this participant open and
        StudyCompleteError if they already finished.
        """
        participant_id = validate_participant_id(participant_id)
        folder = participant_dir(config.data_dir, participant_id)
        ensure_dir(folder)
        lock_fd = _take_session_lock(folder / SESSION_LOCK, participant_id)
        session = cls(config, participant_id, lock_fd)
        try:
            events, session.warnings = read_numbered_events(session.log_path)
            if any(event["event"] == "session_end" for _line, event in events):
                raise _complete_error(participant_id, folder)
            for line, event in events:
                session._apply_logged(event, line)
            session._log = CaptureLog.open(session.log_path)
            session._log_session_start(synthetic)
            if session._state.stage is Stage.TASK and not session._state.environment_open:
                # The previous process ended an environment but stopped before starting the next.
                session._record(session._after_environment_events())
            if session._state.stage is Stage.FINISHED:
                raise _complete_error(participant_id, folder)
        except BaseException:
            session._release()
            raise
        return session

    def _apply_logged(self, event: dict[str, Any], line: int) -> None:
        try:
            self._apply(event)
        except (KeyError, TypeError, ValueError, IndexError, DesignError) as exc:
            problem = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
            self.warnings.append(f"{self.log_path} line {line} ({event['event']} event): {problem}, skipped")

    def _log_session_start(self, synthetic: bool) -> None:
        common = {"participant": self.participant_id, "pid": os.getpid(), "host": socket.gethostname()}
        if self._state.environment_order is not None:
            self._record([{"event": "session_start", "resumed": True, "stage": self._state.stage.value, **common}])
            return
        number = register_participant(self.config.data_dir, self.participant_id)
        order = environment_order(
            self.config.order_mode, self.config.environments,
            seed=self.config.seed, participant_id=self.participant_id, participant_number=number,
        )
        config = self.config.to_json()
        del config["consent_text"]  # logged in full with the consent event
        self._record([{
            "event": "session_start", "resumed": False, **common, "participant_number": number,
            "environment_order": list(order), "order_mode": self.config.order_mode, "synthetic": synthetic,
            "config": config,
        }])

    # ------------------------------------------------------------ state

    @property
    def log_path(self) -> Path:
        return events_path(self.config.data_dir, self.participant_id)

    @property
    def stage(self) -> Stage:
        return self._state.stage

    @property
    def environment_order(self) -> tuple[str, ...]:
        assert self._state.environment_order is not None
        return self._state.environment_order

    @property
    def participant_number(self) -> int:
        """1-based order of first registration in the data folder (used by latin_square)."""
        assert self._state.participant_number is not None
        return self._state.participant_number

    @property
    def synthetic(self) -> bool:
        return self._state.synthetic

    @property
    def current_environment(self) -> str | None:
        """The task environment, "practice" during PRACTICE, None before and after."""
        return self._state.current_environment

    @property
    def environment_index(self) -> int:
        return self._state.environment_index

    @property
    def current_design(self) -> Design:
        """The design being edited: the tutorial sample before practice, then neutral at each new environment."""
        return self._state.current_design or self._tutorial_design

    @property
    def remaining_simulations(self) -> int:
        """Budget left in the current task environment; 0 outside TASK (practice is unlimited)."""
        state = self._state
        if state.stage is not Stage.TASK or state.current_environment is None:
            return 0
        used = len(state.history.get(state.current_environment, []))
        return max(state.budgets[state.current_environment] - used, 0)

    @property
    def environment_budget(self) -> int:
        """The current task environment's budget as it was when it started (0 outside TASK)."""
        env = self._state.current_environment
        return self._state.budgets.get(env, 0) if self._state.stage is Stage.TASK and env else 0

    @property
    def can_simulate(self) -> bool:
        return self._state.stage is Stage.PRACTICE or self.remaining_simulations > 0

    def history(self, environment: str) -> list[SimulationRecord]:
        """This participant's saved simulations in one environment ("practice" included), oldest first."""
        return list(self._state.history.get(environment, []))

    def seconds_until_next_simulation(self, now: float | None = None) -> float:
        """Seconds to wait before the next simulation (the min-gap rule, from the end of the last one here)."""
        gap = self.config.min_seconds_between_simulations
        env = self._state.current_environment
        if gap <= 0 or env is None or self._state.stage not in (Stage.PRACTICE, Stage.TASK):
            return 0.0
        records = self._state.history.get(env)
        if not records:
            return 0.0
        elapsed = (time.time() if now is None else now) - iso_to_epoch(records[-1].finished_at)
        return max(gap - elapsed, 0.0)

    def practice_seconds_left(self, now: float | None = None) -> float | None:
        """Practice time left (wall clock since it started, across reconnects); None: no limit or not practising."""
        limit = self.config.practice_time_limit_s
        started = self._state.practice_started_at
        if self._state.stage is not Stage.PRACTICE or limit <= 0 or started is None:
            return None
        return max(limit - ((time.time() if now is None else now) - started), 0.0)

    # ------------------------------------------------------------ actions

    def accept_consent(self) -> None:
        self._require(Stage.WELCOME, "accept consent")
        self._record([{"event": "consent", "consent_text": self.config.consent_text}])

    def finish_tutorial(self) -> None:
        self._require(Stage.TUTORIAL, "finish the tutorial")
        events: list[dict[str, Any]] = [{"event": "tutorial_end"}]
        if self.config.practice_enabled:
            events.append({"event": "practice_start", "time_limit_s": self.config.practice_time_limit_s})
        else:
            events.append(self._environment_start_event(0))
        self._record(events)

    def finish_practice(self) -> None:
        self._require(Stage.PRACTICE, "finish practice")
        self._record([
            {"event": "practice_end", "simulations": len(self._state.history.get(PRACTICE_ENVIRONMENT, []))},
            self._environment_start_event(0),
        ])

    def next_environment(self) -> None:
        """End the current environment (any budget left is forfeited) and start the next, or finish."""
        self._require(Stage.TASK, "move to the next environment")
        state = self._state
        env = state.current_environment
        end = {
            "event": "environment_end", "environment": env, "index": state.environment_index,
            "simulations": len(state.history.get(env or "", [])), "unused_budget": self.remaining_simulations,
        }
        self._record([end, *self._after_environment_events()])

    def set_design(self, design: Design) -> None:
        """Make ``design`` the current design (logged so that a resume restores it)."""
        if not isinstance(design, Design):
            raise StudyError(f"set_design expects a Design, got {type(design).__name__}")
        if self._state.stage not in (Stage.TUTORIAL, Stage.PRACTICE, Stage.TASK):
            raise ProtocolError(f"cannot edit the design at the {self._state.stage.value} stage")
        if design == self.current_design:
            return
        self._record(
            [{"event": "design_edit", "stage": self._state.stage.value,
              "environment": self._state.current_environment, "design": design_to_dict(design)}],
            durable=False,
        )

    def load_earlier_design(self, version: int) -> Design:
        """Make one of this participant's earlier designs in the current environment the current design."""
        env = self._state.current_environment
        records = self._state.history.get(env or "", [])
        if isinstance(version, bool) or not isinstance(version, int) or not 0 <= version < len(records):
            available = f"0-{len(records) - 1}" if records else "none yet"
            raise ProtocolError(f"no design version {version!r} in {env} (available: {available})")
        design = records[version].design
        self.set_design(design)
        return design

    def record_simulation(
        self, design: Design, result_summary: dict[str, Any], started_at: str, finished_at: str
    ) -> SimulationRecord:
        """Save one simulation (durably, before returning) and make its design the current one.

        In TASK it uses one unit of the environment's budget (ProtocolError when none is left);
        in PRACTICE it is unlimited. ``result_summary`` is ``sim.Result.summary()``.
        """
        with self._mutex:
            stage = self._state.stage
            if stage not in (Stage.PRACTICE, Stage.TASK):
                raise ProtocolError(f"simulations are saved in practice and task only, not at the {stage.value} stage")
            if stage is Stage.TASK and self.remaining_simulations <= 0:
                raise ProtocolError(f"no simulations left in {self._state.current_environment}")
            if not isinstance(design, Design):
                raise StudyError(f"record_simulation expects a Design, got {type(design).__name__}")
            if not isinstance(result_summary, dict):
                kind = type(result_summary).__name__
                raise StudyError(f"record_simulation expects a result summary dict, got {kind}")
            for name, stamp in (("started_at", started_at), ("finished_at", finished_at)):
                try:
                    iso_to_epoch(stamp)
                except (TypeError, ValueError):
                    raise StudyError(f"record_simulation: {name} must be an ISO 8601 time, got {stamp!r}") from None
            env = self._state.current_environment
            assert env is not None
            self._record([{
                "event": "simulation", "stage": stage.value, "environment": env,
                "version": len(self._state.history.get(env, [])),
                "design": design_to_dict(design), "genome": design_to_genome(design).tolist(),
                "result": json_ready(result_summary), "started_at": started_at, "finished_at": finished_at,
            }])
            return self._state.history[env][-1]

    def close(self) -> None:
        """Log the disconnect and release the participant lock (safe to call twice)."""
        with self._mutex:
            if self._log is not None and self._lock_fd is not None:
                # Nothing of the participant's work is in this event: the lock is released even if it fails.
                with contextlib.suppress(StudyError):
                    self._record([{"event": "session_close", "stage": self._state.stage.value}])
            self._release()

    def __enter__(self) -> StudySession:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------ internals

    def _require(self, stage: Stage, action: str) -> None:
        if self._state.stage is not stage:
            raise ProtocolError(f"cannot {action} at the {self._state.stage.value} stage (only at {stage.value})")

    def _environment_start_event(self, index: int) -> dict[str, Any]:
        return {
            "event": "environment_start", "environment": self.environment_order[index], "index": index,
            "budget": self.config.simulations_per_environment,
        }

    def _after_environment_events(self, index: int | None = None) -> list[dict[str, Any]]:
        index = self._state.environment_index if index is None else index
        if index + 1 < len(self.environment_order):
            return [self._environment_start_event(index + 1)]
        return [{"event": "session_end"}]

    def _record(self, events: list[dict[str, Any]], *, durable: bool = True) -> None:
        with self._mutex:
            if self._log is None:
                raise StudyError(f"session for {self.participant_id} is closed")
            for record in self._log.append_many(events, durable=durable):
                self._apply(record)

    def _apply(self, event: dict[str, Any]) -> None:
        """Change the state as one logged event says (the single code path for live actions and resume)."""
        state = self._state
        kind = event["event"]
        if kind == "session_start":
            if state.environment_order is None and "environment_order" in event:
                state.environment_order = tuple(str(name) for name in event["environment_order"])
                state.participant_number = int(event["participant_number"])
                state.synthetic = bool(event.get("synthetic", False))
        elif kind == "consent":
            state.stage = Stage.TUTORIAL
        elif kind == "practice_start":
            state.stage = Stage.PRACTICE
            state.current_environment = PRACTICE_ENVIRONMENT
            state.current_design = neutral_design()
            state.practice_started_at = iso_to_epoch(event["time"])
        elif kind == "environment_start":
            state.stage = Stage.TASK
            state.environment_index = int(event["index"])
            state.current_environment = str(event["environment"])
            state.budgets[state.current_environment] = int(event["budget"])
            state.environment_open = True
            state.current_design = neutral_design()
        elif kind == "design_edit":
            if event.get("environment") == state.current_environment:
                state.current_design = design_from_dict(event["design"])
        elif kind == "simulation":
            env = str(event["environment"])
            record = SimulationRecord(
                environment=env, version=int(event["version"]), design=design_from_dict(event["design"]),
                genome=[float(g) for g in event["genome"]], result=dict(event["result"]),
                started_at=str(event["started_at"]), finished_at=str(event["finished_at"]),
            )
            state.history.setdefault(env, []).append(record)
            if env == state.current_environment:
                state.current_design = record.design
        elif kind == "environment_end":
            state.environment_open = False
        elif kind == "session_end":
            state.stage = Stage.FINISHED
            state.current_environment = None
            state.environment_open = False
        # tutorial_end, practice_end, session_close and unknown events carry no state.

    def _release(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor drops the flock
            self._lock_fd = None


def _take_session_lock(path: Path, participant_id: str) -> int:
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise StudyError(f"cannot create lock file {path}: {exc.strerror or exc}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        pid, since = _lock_holder(fd)
        os.close(fd)
        raise SessionLockedError(
            f"participant {participant_id} is already running in another process; close that session first",
            participant_id=participant_id, pid=pid, since=since,
        ) from None
    # Who holds the lock and since when, for a later connection's take-over offer.
    since_text = datetime.now().astimezone().isoformat(timespec="seconds")
    record = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": since_text})
    os.ftruncate(fd, 0)
    os.pwrite(fd, record.encode() + b"\n", 0)
    return fd


def _lock_holder(fd: int) -> tuple[int | None, datetime | None]:
    """The pid and start time the lock holder wrote into the lock file, if readable."""
    try:
        record = json.loads(os.pread(fd, 4096, 0))
        return int(record["pid"]), datetime.fromisoformat(record["since"])
    except (OSError, ValueError, KeyError, TypeError):
        return None, None


def take_over_session(
    config: StudyConfig, participant_id: str, *, timeout_s: float = 10.0, synthetic: bool = False
) -> StudySession:
    """Open ``participant_id``'s session held by another process: ask that process to end (SIGTERM), wait for it.

    The holder saves and closes its session on SIGTERM (the study app does);
    raises SessionLockedError if the lock is still held after ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    signalled: int | None = None
    while True:
        try:
            return StudySession.open(config, participant_id, synthetic=synthetic)
        except SessionLockedError as exc:
            if exc.pid is not None and exc.pid != signalled and exc.pid != os.getpid():
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(exc.pid, signal.SIGTERM)
                signalled = exc.pid
            if time.monotonic() > deadline:
                raise
        time.sleep(0.05)


def _complete_error(participant_id: str, folder: Path) -> StudyCompleteError:
    return StudyCompleteError(
        f"the study is complete for participant {participant_id} (data in {folder}); a finished participant "
        "cannot redo it"
    )
