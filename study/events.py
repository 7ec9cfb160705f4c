"""The capture log's events: one frozen dataclass per kind, each with ``to_json`` / ``from_json``, and one parser.

Every line of a capture log (and of the data folder's registry) is one event,
``{"event": KIND, "time": ISO 8601 UTC, ...fields}``. ``parse_event`` is the
only reader of that form: the session (resume), the export, the replay and the
app all see these objects, never the dicts, so they agree on what a line means.
A line whose content does not fit its kind raises ``EventError`` (a
ValueError naming the field); the readers report it with its line number and
skip it.

Format versions (``format_version`` in every ``session_start``):

- 1: ``session_start`` first (written when the ID was entered), then
  ``consent``. Logs written before the field existed have none and are
  version 1 (their content is the same).
- 2: ``consent`` first, with ``consent_version``: nothing is written for a
  participant before they agree, so the log (and their folder and number)
  begins with their consent; the first ``session_start`` follows it in the
  same write. Both versions are read (the state does not depend on the order
  of those two events).

A log that names a newer version is refused by ``check_format_version``
(never half-read), so an older install cannot misread a newer study's data.

The simulation event's one rule for the genome: the design is the record and
the genome is derived from it, so a missing genome is recomputed from the
design; a genome that is there but is not 53 numbers is damage (the line is
skipped, as is a result whose fitness is not a number or null).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from datetime import datetime
from typing import Any, ClassVar, Self

from evorobogami.sim.design import GENOME_LENGTH, Design, design_from_dict, design_to_dict, design_to_genome
from evorobogami.sim.summary import ResultSummary
from evorobogami.study.order import OrderMode

FORMAT_VERSION = 2
READABLE_FORMAT_VERSIONS = (1, 2)
PRACTICE_ENVIRONMENT = "practice"


class Stage(enum.StrEnum):
    """Where a participant is in the study. A log line holds the value (``"task"``), as it always has."""

    WELCOME = "welcome"
    TUTORIAL = "tutorial"
    PRACTICE = "practice"
    TASK = "task"
    FINISHED = "finished"


class EventError(ValueError):
    """An event's content is damaged or of the wrong type; the message names the field."""


# ---------------------------------------------------------------- reading fields


class _Fields:
    """Typed access to one event's JSON fields; every problem is an EventError naming the field."""

    def __init__(self, data: Mapping[str, Any]) -> None:
        self._data = data

    def has(self, name: str) -> bool:
        return name in self._data

    def raw(self, name: str) -> Any:
        if name not in self._data:
            raise EventError(f"missing field '{name}'")
        return self._data[name]

    def text(self, name: str, *, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name)
        if not isinstance(value, str):
            raise EventError(f"field '{name}': {value!r} is not text")
        if choices is not None and value not in choices:
            raise EventError(f"field '{name}': {value!r} is not one of {', '.join(choices)}")
        return value

    def optional_text(self, name: str) -> str | None:
        return None if self._data.get(name) is None else self.text(name)

    def order_mode(self, name: str) -> OrderMode | None:
        if self.optional_text(name) is None:
            return None
        return OrderMode(self.text(name, choices=tuple(mode.value for mode in OrderMode)))

    def stage(self, name: str, *, choices: tuple[Stage, ...] = tuple(Stage)) -> Stage:
        return Stage(self.text(name, choices=tuple(stage.value for stage in choices)))

    def whole(self, name: str, *, minimum: int = 0) -> int:
        value = self.raw(name)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise EventError(f"field '{name}': {value!r} is not a whole number >= {minimum}")
        return value

    def number(self, name: str) -> float:
        value = self.raw(name)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise EventError(f"field '{name}': {value!r} is not a number")
        return float(value)

    def flag(self, name: str, default: bool | None = None) -> bool:
        if default is not None and name not in self._data:
            return default
        value = self.raw(name)
        if not isinstance(value, bool):
            raise EventError(f"field '{name}': {value!r} is not true or false")
        return value

    def time(self, name: str) -> str:
        value = self.text(name)
        try:
            datetime.fromisoformat(value)
        except ValueError:
            raise EventError(f"field '{name}': {value!r} is not an ISO 8601 time") from None
        return value

    def design(self, name: str) -> Design:
        return design_from_dict(self.raw(name))  # DesignError (a ValueError) names the design field

    def object(self, name: str) -> dict[str, Any]:
        value = self.raw(name)
        if not isinstance(value, dict):
            raise EventError(f"field '{name}': expected an object")
        return value


# ---------------------------------------------------------------- the events


@dataclass(frozen=True, kw_only=True)
class Event:
    """The fields every event has. ``time`` is stamped by the log when the event is appended."""

    KIND: ClassVar[str] = ""
    time: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"event": self.KIND, "time": self.time, **self._fields_json()}

    def _fields_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "time"}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The event of one log line (already checked to be an object of this kind); EventError if damaged."""
        reader = _Fields(data)
        event = cls._from_fields(reader)
        return replace(event, time=reader.time("time"))

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls()

    def stamped(self, time: str) -> Self:
        return self if self.time else replace(self, time=time)

    @property
    def epoch(self) -> float:
        """``time`` as seconds since the epoch."""
        return datetime.fromisoformat(self.time).timestamp()


@dataclass(frozen=True, kw_only=True)
class SessionStart(Event):
    """A process opened the session. The first one (``resumed`` false) fixes the order and the number."""

    KIND: ClassVar[str] = "session_start"
    participant: str
    pid: int
    host: str
    resumed: bool
    format_version: int = FORMAT_VERSION
    stage: Stage | None = None  # resumed only: the stage it resumed at
    participant_number: int | None = None  # the first one only, from here to `config`
    environment_order: tuple[str, ...] | None = None
    order_mode: OrderMode | None = None  # None in logs written before it was logged
    synthetic: bool = False
    config: Mapping[str, Any] | None = None

    def _fields_json(self) -> dict[str, Any]:
        common = {"resumed": self.resumed, "participant": self.participant, "pid": self.pid, "host": self.host,
                  "format_version": self.format_version}
        if self.resumed:
            return {**common, "stage": None if self.stage is None else self.stage.value}
        assert self.environment_order is not None
        return {**common, "participant_number": self.participant_number,
                "environment_order": list(self.environment_order),
                "order_mode": None if self.order_mode is None else self.order_mode.value,
                "synthetic": self.synthetic, "config": dict(self.config or {})}

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        version = f.whole("format_version", minimum=1) if f.has("format_version") else 1
        resumed = f.flag("resumed")
        common: dict[str, Any] = {"participant": f.text("participant"), "pid": f.whole("pid"),
                                  "host": f.text("host"), "resumed": resumed, "format_version": version}
        if resumed:
            return cls(**common, stage=f.stage("stage") if f.optional_text("stage") is not None else None)
        order = f.raw("environment_order")
        if not isinstance(order, list) or not order or not all(isinstance(name, str) for name in order):
            raise EventError(f"field 'environment_order': {order!r} is not a list of environment names")
        return cls(**common, participant_number=f.whole("participant_number", minimum=1),
                   environment_order=tuple(order), order_mode=f.order_mode("order_mode"),
                   synthetic=f.flag("synthetic", default=False),
                   config=f.object("config") if f.has("config") else None)


@dataclass(frozen=True, kw_only=True)
class Consent(Event):
    """The participant agreed to ``consent_text`` (the config's ``consent_version``; None in version 1 logs)."""

    KIND: ClassVar[str] = "consent"
    consent_text: str
    consent_version: str | None = None

    def _fields_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {"consent_text": self.consent_text}
        if self.consent_version is not None:
            data["consent_version"] = self.consent_version
        return data

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(consent_text=f.text("consent_text"), consent_version=f.optional_text("consent_version"))


@dataclass(frozen=True, kw_only=True)
class TutorialEnd(Event):
    KIND: ClassVar[str] = "tutorial_end"


@dataclass(frozen=True, kw_only=True)
class PracticeStart(Event):
    KIND: ClassVar[str] = "practice_start"
    time_limit_s: float

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(time_limit_s=f.number("time_limit_s"))


@dataclass(frozen=True, kw_only=True)
class PracticeEnd(Event):
    KIND: ClassVar[str] = "practice_end"
    simulations: int

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(simulations=f.whole("simulations"))


@dataclass(frozen=True, kw_only=True)
class EnvironmentStart(Event):
    KIND: ClassVar[str] = "environment_start"
    environment: str
    index: int
    budget: int

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(environment=f.text("environment"), index=f.whole("index"), budget=f.whole("budget"))


@dataclass(frozen=True, kw_only=True)
class EnvironmentEnd(Event):
    KIND: ClassVar[str] = "environment_end"
    environment: str
    index: int
    simulations: int
    unused_budget: int

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(environment=f.text("environment"), index=f.whole("index"), simulations=f.whole("simulations"),
                   unused_budget=f.whole("unused_budget"))


@dataclass(frozen=True, kw_only=True)
class DesignEdit(Event):
    """The current design changed (flushed, not fsynced: cheap to redo)."""

    KIND: ClassVar[str] = "design_edit"
    stage: Stage
    environment: str | None
    design: Design

    def _fields_json(self) -> dict[str, Any]:
        return {"stage": self.stage.value, "environment": self.environment, "design": design_to_dict(self.design)}

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(stage=f.stage("stage"), environment=f.optional_text("environment"),
                   design=f.design("design"))


@dataclass(frozen=True, kw_only=True)
class SimulationRecord(Event):
    """One saved simulation: ``version`` counts from 0 within its environment (practice included)."""

    KIND: ClassVar[str] = "simulation"
    stage: Stage  # PRACTICE or TASK
    environment: str
    version: int
    design: Design
    genome: tuple[float, ...] = field(default=())
    result: ResultSummary
    started_at: str
    finished_at: str

    def __post_init__(self) -> None:
        if not self.genome:  # the genome is derived from the design (see the module docstring)
            object.__setattr__(self, "genome", tuple(float(g) for g in design_to_genome(self.design)))

    @property
    def fitness(self) -> float | None:
        """Fitness in metres; None for a failed evaluation."""
        return self.result.fitness

    @property
    def started_epoch(self) -> float:
        return datetime.fromisoformat(self.started_at).timestamp()

    @property
    def finished_epoch(self) -> float:
        return datetime.fromisoformat(self.finished_at).timestamp()

    def _fields_json(self) -> dict[str, Any]:
        return {"stage": self.stage.value, "environment": self.environment, "version": self.version,
                "design": design_to_dict(self.design), "genome": list(self.genome),
                "result": self.result.to_json(), "started_at": self.started_at, "finished_at": self.finished_at}

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        environment = f.text("environment")
        version = f.whole("version")
        design = f.design("design")
        genome: tuple[float, ...] = ()
        if f.has("genome"):
            raw = f.raw("genome")
            if not (isinstance(raw, list) and len(raw) == GENOME_LENGTH and all(
                    isinstance(g, int | float) and not isinstance(g, bool) and math.isfinite(g) for g in raw)):
                raise EventError(f"field 'genome': not a list of {GENOME_LENGTH} numbers")
            genome = tuple(float(g) for g in raw)
        result = ResultSummary.from_json(f.raw("result"))
        started_at, finished_at = f.time("started_at"), f.time("finished_at")
        default_stage = Stage.PRACTICE if environment == PRACTICE_ENVIRONMENT else Stage.TASK
        stage = f.stage("stage", choices=(Stage.PRACTICE, Stage.TASK)) if f.has("stage") else default_stage
        return cls(stage=stage, environment=environment, version=version, design=design, genome=genome,
                   result=result, started_at=started_at, finished_at=finished_at)


@dataclass(frozen=True, kw_only=True)
class SessionEnd(Event):
    """The participant finished the study."""

    KIND: ClassVar[str] = "session_end"


@dataclass(frozen=True, kw_only=True)
class SessionClose(Event):
    """The process closed the session (quit, disconnect); a kill -9 leaves none."""

    KIND: ClassVar[str] = "session_close"
    stage: Stage

    def _fields_json(self) -> dict[str, Any]:
        return {"stage": self.stage.value}

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(stage=f.stage("stage"))


@dataclass(frozen=True, kw_only=True)
class Registered(Event):
    """A line of the data folder's registry: a participant's number (``rebuilt``: recovered from their log)."""

    KIND: ClassVar[str] = "registered"
    participant: str
    number: int
    rebuilt: bool = False

    def _fields_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {"participant": self.participant, "number": self.number}
        if self.rebuilt:
            data["rebuilt"] = True
        return data

    @classmethod
    def _from_fields(cls, f: _Fields) -> Self:
        return cls(participant=f.text("participant"), number=f.whole("number", minimum=1),
                   rebuilt=f.flag("rebuilt", default=False))


EVENT_TYPES: dict[str, type[Event]] = {
    kind.KIND: kind
    for kind in (SessionStart, Consent, TutorialEnd, PracticeStart, PracticeEnd, EnvironmentStart, EnvironmentEnd,
                 DesignEdit, SimulationRecord, SessionEnd, SessionClose, Registered)
}


def parse_event(data: Mapping[str, Any]) -> Event:
    """The typed event of one log line's JSON object; EventError (or DesignError) naming the field if damaged."""
    kind = data.get("event")
    event_type = EVENT_TYPES.get(kind) if isinstance(kind, str) else None
    if event_type is None:
        raise EventError(f"unknown event kind {kind!r}")
    return event_type.from_json(data)


def format_version_problem(event: Event) -> str | None:
    """Why a log whose ``session_start`` is this one cannot be read here (None: it can)."""
    if isinstance(event, SessionStart) and event.format_version not in READABLE_FORMAT_VERSIONS:
        readable = ", ".join(str(v) for v in READABLE_FORMAT_VERSIONS)
        return (f"it is capture-log format version {event.format_version}, and this evorobogami reads version "
                f"{readable} only: use a newer evorobogami")
    return None
