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
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

from evorobogami import data_file
from evorobogami.fields import is_whole
from evorobogami.sim.design import Design, design_to_genome, load_design, neutral_design
from evorobogami.sim.summary import ResultSummary
from evorobogami.study import lock
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ProtocolError, StudyCompleteError, StudyError
from evorobogami.study.events import (
    PRACTICE_ENVIRONMENT,
    Consent,
    DesignEdit,
    EnvironmentEnd,
    EnvironmentStart,
    Event,
    PracticeEnd,
    PracticeStart,
    SessionClose,
    SessionEnd,
    SessionStart,
    SimulationRecord,
    Stage,
    TutorialEnd,
)
from evorobogami.study.lock import LockHolder
from evorobogami.study.log import CaptureLog, iso_to_epoch, read_log
from evorobogami.study.order import environment_order
from evorobogami.study.participant import validate_participant_id
from evorobogami.study.registry import (
    SESSION_LOCK,
    check_data_folder,
    ensure_dir,
    events_path,
    participant_dir,
    register_participant,
)

__all__ = ["PRACTICE_ENVIRONMENT", "LockHolder", "SimulationRecord", "Stage", "StudySession",
           "session_lock_holder", "take_over_session"]
TUTORIAL_DESIGN_PATH = data_file("designs", "tutorial.json")


class _OutOfOrderError(ValueError):
    """A logged event that cannot follow the ones before it (lines moved or reversed)."""


_STAGE_RANK = {stage: rank for rank, stage in enumerate(
    (Stage.WELCOME, Stage.TUTORIAL, Stage.PRACTICE, Stage.TASK, Stage.FINISHED))}
# A clock stepped back (NTP) dates an event a little before the one before it; more than this is a reordered log.
_CLOCK_SLACK_S = 300.0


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
    # The practice clock counts connected time only: seconds used in earlier connections, and since when
    # this connection has been practising (None: not practising, or not connected).
    practice_used_s: float = 0.0
    practice_connected_since: float | None = None
    last_event_epoch: float | None = None

    def pause_practice_clock(self, at_epoch: float | None) -> None:
        """Stop the practice clock at ``at_epoch`` (a close, the end of practice, or a connection's last event)."""
        if self.practice_connected_since is not None and at_epoch is not None:
            self.practice_used_s += max(at_epoch - self.practice_connected_since, 0.0)
        self.practice_connected_since = None


class StudySession:
    """One participant's progress through the study, backed by their capture log.

    Open with ``StudySession.open(config, participant_id)``; the session holds
    an exclusive lock on the participant until ``close()`` (or the process
    ends). Problems found in the log are in ``warnings``.
    """

    def __init__(self, config: StudyConfig, participant_id: str, *, synthetic: bool = False) -> None:
        self.config = config
        self.participant_id = participant_id
        self.warnings: list[str] = []
        self._synthetic = synthetic
        self._lock_fd: int | None = None
        self._log: CaptureLog | None = None
        self._state = _State()
        self._tutorial_design = load_design(TUTORIAL_DESIGN_PATH)
        self._mutex = threading.RLock()
        self._closed = False

    # ------------------------------------------------------------ opening

    @classmethod
    def open(cls, config: StudyConfig, participant_id: str, *, synthetic: bool = False) -> StudySession:
        """Resume a participant's session, or begin a new one; ``synthetic`` marks a scripted, non-human participant.

        A new participant's session writes nothing (no folder, number or log) until ``accept_consent``.
        Raises SessionLockedError if another process has this participant open and
        StudyCompleteError if they already finished.
        """
        participant_id = validate_participant_id(participant_id)
        ensure_dir(config.data_dir)  # the study's folder, not the participant's: a bad one is reported at once
        check_data_folder(config.data_dir, participant_id)  # a link in it is refused before anything is created
        session = cls(config, participant_id, synthetic=synthetic)
        if participant_dir(config.data_dir, participant_id).exists():
            session._attach()
        return session

    def _attach(self) -> None:
        """Take this participant's lock and rebuild the state from their log; log the resume if it has begun.

        The folder exists. A log without a ``session_start`` (none, or a crash before the first write) is
        left as it is: the consent writes the first events.
        """
        folder = participant_dir(self.config.data_dir, self.participant_id)
        self._lock_fd = lock.take(folder / SESSION_LOCK, self.participant_id, root=self.config.data_dir)
        try:
            contents = read_log(self.log_path, root=self.config.data_dir)
            self.warnings = contents.warnings
            if any(isinstance(event, SessionEnd) for _line, event in contents.events):
                raise _complete_error(self.participant_id, folder)
            for line, event in contents.events:
                self._apply_logged(event, line)
            if self._state.environment_order is None:
                return
            self._log = CaptureLog.open(self.log_path, root=self.config.data_dir)
            self._record([SessionStart(participant=self.participant_id, pid=os.getpid(), host=socket.gethostname(),
                                       resumed=True, stage=self._state.stage)])
            if self._state.stage is Stage.TASK and not self._state.environment_open:
                # The previous process ended an environment but stopped before starting the next.
                self._record(self._after_environment_events())
            if self._state.stage is Stage.FINISHED:
                raise _complete_error(self.participant_id, folder)
        except BaseException:
            self._release()
            raise

    def _apply_logged(self, event: Event, line: int) -> None:
        """Apply one event read back from the log; one that does not fit the state so far is reported and skipped."""
        try:
            self._check_fits(event)
        except _OutOfOrderError as exc:
            # Lines moved or reversed by hand: going on would append to a history that never happened (and open
            # the session at the wrong stage). Refused, for the experimenter to restore the log.
            raise StudyError(f"capture log {self.log_path} line {line} ({event.KIND} event): {exc}; restore the "
                             "log from a backup (or move it away) before this participant goes on") from exc
        except ValueError as exc:
            self.warnings.append(f"{self.log_path} line {line} ({event.KIND} event): {exc}, skipped")
            return
        self._apply(event)

    def _check_fits(self, event: Event) -> None:
        state = self._state
        order = state.environment_order
        if isinstance(event, EnvironmentStart) and order is not None and (
            event.index >= len(order) or order[event.index] != event.environment
        ):
            raise ValueError(f"environment {event.environment!r} is not number {event.index} of the order")
        # Out of order (lines swapped or reversed by hand): an event that takes the session back, or comes
        # before the session began. Refused (``_OutOfOrderError``), not skipped: see ``_apply_logged``.
        if order is None and not isinstance(event, SessionStart | Consent):  # a log begins: consent, session_start
            raise _OutOfOrderError("an event before the session's first start: the log is out of order")
        rank = _STAGE_RANK[state.stage]
        if isinstance(event, Consent) and rank > _STAGE_RANK[Stage.WELCOME]:
            raise _OutOfOrderError("consent after the tutorial had begun: the log is out of order")
        if isinstance(event, PracticeStart) and rank > _STAGE_RANK[Stage.PRACTICE]:
            raise _OutOfOrderError("practice after the task had begun: the log is out of order")
        if isinstance(event, EnvironmentStart) and state.stage is Stage.TASK and event.index <= state.environment_index:
            raise _OutOfOrderError(f"environment {event.index} starts after environment {state.environment_index}: "
                                   "the log is out of order")
        if state.last_event_epoch is not None and event.epoch < state.last_event_epoch - _CLOCK_SLACK_S:
            raise _OutOfOrderError(f"dated {state.last_event_epoch - event.epoch:.0f} s before the event before it: "
                                   "the log is out of order")
        # An event that does not fit where the session is (a line before it lost or damaged): skipped.
        if isinstance(event, EnvironmentStart) and not _STAGE_RANK[Stage.TUTORIAL] <= rank <= _STAGE_RANK[Stage.TASK]:
            raise ValueError(f"environment {event.index} starts at stage {state.stage.value}")
        if isinstance(event, SessionEnd) and state.stage is not Stage.TASK:
            raise ValueError(f"the session ends at stage {state.stage.value}")
        if isinstance(event, SimulationRecord):
            in_practice = event.environment == PRACTICE_ENVIRONMENT
            expected_stage = Stage.PRACTICE if in_practice else Stage.TASK
            if state.stage is not expected_stage or state.current_environment != event.environment:
                raise ValueError(f"a simulation in {event.environment} while the session is at {state.stage.value}"
                                 + (f" in {state.current_environment}" if state.current_environment else ""))
            earlier = state.history.get(event.environment, [])
            if any(record.version == event.version for record in earlier):
                # A duplicated line would otherwise spend one more simulation of the participant's budget.
                raise ValueError(f"a second record of version {event.version} in {event.environment} (a duplicated "
                                 "line?), not counted again")

    def _first_session_start(self) -> SessionStart:
        """The session's first start: the participant's number (registered now) and environment order."""
        number = register_participant(self.config.data_dir, self.participant_id)
        order = environment_order(
            self.config.order_mode, self.config.environments,
            seed=self.config.seed, participant_id=self.participant_id, participant_number=number,
        )
        config = self.config.to_json()
        del config["consent_text"], config["consent_version"]  # logged with the consent event
        return SessionStart(
            resumed=False, participant=self.participant_id, pid=os.getpid(), host=socket.gethostname(),
            participant_number=number, environment_order=tuple(order), order_mode=self.config.order_mode,
            synthetic=self._synthetic, config=config,
        )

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
        elapsed = (time.time() if now is None else now) - records[-1].finished_epoch
        return max(gap - elapsed, 0.0)

    def practice_seconds_left(self, now: float | None = None) -> float | None:
        """Practice time left, counting connected time only (across reconnects); None: no limit or not practising.

        A connection's time ends at its ``session_close``, or, when it ended without one (kill -9), at its last
        event: the time a participant was disconnected is never charged to them.
        """
        state = self._state
        limit = self.config.practice_time_limit_s
        if state.stage is not Stage.PRACTICE or limit <= 0:
            return None
        used = state.practice_used_s
        if state.practice_connected_since is not None:
            used += max((time.time() if now is None else now) - state.practice_connected_since, 0.0)
        return max(limit - used, 0.0)

    # ------------------------------------------------------------ actions

    def accept_consent(self) -> None:
        """Record the consent; for a new participant this is when their folder, number and log are created.

        SessionLockedError if another connection with this ID consented first and still has it open.
        """
        self._require(Stage.WELCOME, "accept consent")
        with self._mutex:
            if self._closed:
                raise StudyError(f"session for {self.participant_id} is closed")
            if self._lock_fd is None:
                ensure_dir(participant_dir(self.config.data_dir, self.participant_id), root=self.config.data_dir)
                self._attach()
                if self._state.stage is not Stage.WELCOME:
                    return  # they consented in another connection meanwhile: this one resumes where that left off
            if self._log is None:
                self._log = CaptureLog.open(self.log_path, root=self.config.data_dir)
            events: list[Event] = [
                Consent(consent_text=self.config.consent_text, consent_version=self.config.consent_version),
            ]
            if self._state.environment_order is None:
                events.append(self._first_session_start())
            self._record(events)

    def finish_tutorial(self) -> None:
        self._require(Stage.TUTORIAL, "finish the tutorial")
        events: list[Event] = [TutorialEnd()]
        if self.config.practice_enabled:
            events.append(PracticeStart(time_limit_s=self.config.practice_time_limit_s))
        else:
            events.append(self._environment_start_event(0))
        self._record(events)

    def finish_practice(self) -> None:
        self._require(Stage.PRACTICE, "finish practice")
        self._record([
            PracticeEnd(simulations=len(self._state.history.get(PRACTICE_ENVIRONMENT, []))),
            self._environment_start_event(0),
        ])

    def next_environment(self) -> None:
        """End the current environment (any budget left is forfeited) and start the next, or finish."""
        self._require(Stage.TASK, "move to the next environment")
        state = self._state
        env = state.current_environment
        assert env is not None
        end = EnvironmentEnd(
            environment=env, index=state.environment_index, simulations=len(state.history.get(env, [])),
            unused_budget=self.remaining_simulations,
        )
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
            [DesignEdit(stage=self._state.stage, environment=self._state.current_environment, design=design)],
            durable=False,
        )

    def load_earlier_design(self, version: int) -> Design:
        """Make one of this participant's earlier designs in the current environment the current design."""
        env = self._state.current_environment
        records = self._state.history.get(env or "", [])
        if not is_whole(version) or not 0 <= version < len(records):
            available = f"0-{len(records) - 1}" if records else "none yet"
            raise ProtocolError(f"no design version {version!r} in {env} (available: {available})")
        design = records[version].design
        self.set_design(design)
        return design

    def record_simulation(
        self, design: Design, result: ResultSummary, started_at: str, finished_at: str
    ) -> SimulationRecord:
        """Save one simulation (durably, before returning) and make its design the current one.

        In TASK it uses one unit of the environment's budget (ProtocolError when none is left);
        in PRACTICE it is unlimited. ``result`` is ``sim.Result.summary()``.
        """
        with self._mutex:
            stage = self._state.stage
            if stage not in (Stage.PRACTICE, Stage.TASK):
                raise ProtocolError(f"simulations are saved in practice and task only, not at the {stage.value} stage")
            if stage is Stage.TASK and self.remaining_simulations <= 0:
                raise ProtocolError(f"no simulations left in {self._state.current_environment}")
            if not isinstance(design, Design):
                raise StudyError(f"record_simulation expects a Design, got {type(design).__name__}")
            if not isinstance(result, ResultSummary):
                raise StudyError(f"record_simulation expects a ResultSummary, got {type(result).__name__}")
            for name, stamp in (("started_at", started_at), ("finished_at", finished_at)):
                try:
                    iso_to_epoch(stamp)
                except (TypeError, ValueError):
                    raise StudyError(f"record_simulation: {name} must be an ISO 8601 time, got {stamp!r}") from None
            env = self._state.current_environment
            assert env is not None
            self._record([SimulationRecord(
                stage=stage, environment=env, version=len(self._state.history.get(env, [])), design=design,
                genome=tuple(float(g) for g in design_to_genome(design)), result=result,
                started_at=started_at, finished_at=finished_at,
            )])
            return self._state.history[env][-1]

    def close(self) -> None:
        """Log the disconnect and release the participant lock (safe to call twice)."""
        with self._mutex:
            if self._log is not None and self._lock_fd is not None:
                # Nothing of the participant's work is in this event: the lock is released even if it fails.
                with contextlib.suppress(StudyError):
                    self._record([SessionClose(stage=self._state.stage)])
            self._release()
            self._closed = True

    def __enter__(self) -> StudySession:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------ internals

    def _require(self, stage: Stage, action: str) -> None:
        if self._state.stage is not stage:
            raise ProtocolError(f"cannot {action} at the {self._state.stage.value} stage (only at {stage.value})")

    def _environment_start_event(self, index: int) -> EnvironmentStart:
        return EnvironmentStart(
            environment=self.environment_order[index], index=index, budget=self.config.simulations_per_environment,
        )

    def _after_environment_events(self, index: int | None = None) -> list[Event]:
        index = self._state.environment_index if index is None else index
        if index + 1 < len(self.environment_order):
            return [self._environment_start_event(index + 1)]
        return [SessionEnd()]

    def _record(self, events: list[Event], *, durable: bool = True) -> None:
        with self._mutex:
            if self._log is None:
                raise StudyError(f"session for {self.participant_id} is closed")
            for record in self._log.append_many(events, durable=durable):
                self._apply(record)

    def _apply(self, event: Event) -> None:
        """Change the state as one logged event says (the single code path for live actions and resume)."""
        state = self._state
        match event:
            case SessionStart():
                if state.environment_order is None and not event.resumed:
                    state.environment_order = event.environment_order
                    state.participant_number = event.participant_number
                    state.synthetic = event.synthetic
                # A new connection: the previous one, if it ended without a close, ended at its last event.
                state.pause_practice_clock(state.last_event_epoch)
                if state.stage is Stage.PRACTICE:
                    state.practice_connected_since = event.epoch
            case Consent():
                state.stage = Stage.TUTORIAL
            case PracticeStart():
                state.stage = Stage.PRACTICE
                state.current_environment = PRACTICE_ENVIRONMENT
                state.current_design = neutral_design()
                state.practice_used_s = 0.0
                state.practice_connected_since = event.epoch
            case PracticeEnd():
                state.pause_practice_clock(event.epoch)
            case EnvironmentStart():
                state.pause_practice_clock(event.epoch)
                state.stage = Stage.TASK
                state.environment_index = event.index
                state.current_environment = event.environment
                state.budgets[event.environment] = event.budget
                state.environment_open = True
                state.current_design = neutral_design()
            case DesignEdit():
                if event.environment == state.current_environment:
                    state.current_design = event.design
            case SimulationRecord():
                state.history.setdefault(event.environment, []).append(event)
                if event.environment == state.current_environment:
                    state.current_design = event.design
            case EnvironmentEnd():
                state.environment_open = False
            case SessionEnd():
                state.stage = Stage.FINISHED
                state.current_environment = None
                state.environment_open = False
            case SessionClose():
                state.pause_practice_clock(event.epoch)
            # tutorial_end and registry events carry no state.
        state.last_event_epoch = event.epoch

    def _release(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None
        if self._lock_fd is not None:
            lock.release(self._lock_fd)
            self._lock_fd = None


def session_lock_holder(config: StudyConfig, participant_id: str) -> LockHolder | None:
    """Who has this participant open right now (None: nobody), without taking the lock or creating anything.

    For the welcome screen: checked as soon as the ID is entered, before consent.
    """
    participant_id = validate_participant_id(participant_id)
    return lock.holder(participant_dir(config.data_dir, participant_id) / SESSION_LOCK, root=config.data_dir)


def take_over_session(
    config: StudyConfig, participant_id: str, *, timeout_s: float = 10.0, synthetic: bool = False
) -> StudySession:
    """Open this participant's session here, asking the process that holds it to end first (``lock.take_over``).

    SessionLockedError (with the holder's pid and since) if the holder cannot be signalled or does not let go.
    """
    participant_id = validate_participant_id(participant_id)
    path = participant_dir(config.data_dir, participant_id) / SESSION_LOCK
    lock.take_over(path, participant_id, root=config.data_dir, timeout_s=timeout_s)
    return StudySession.open(config, participant_id, synthetic=synthetic)


def _complete_error(participant_id: str, folder: Path) -> StudyCompleteError:
    return StudyCompleteError(
        f"the study is complete for participant {participant_id} (data in {folder}); a finished participant "
        "cannot redo it"
    )
