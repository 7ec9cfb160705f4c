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
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from datetime import datetime
from typing import Any, ClassVar, Self

from evorobogami.fields import Fields, FieldTypeError, list_of, member, number, text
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


def _fields(data: Mapping[str, Any]) -> Fields:
    """The reader of one event's fields: every problem is an EventError naming the field."""
    return Fields(data, EventError, missing="missing field '{name}'")


def _iso_time(value: object) -> str:
    stamp = text(value)
    try:
        datetime.fromisoformat(stamp)
    except ValueError:
        raise FieldTypeError(value, "an ISO 8601 time") from None
    return stamp


def _order_mode(value: object) -> OrderMode:
    return member(value, OrderMode)


def _environment_names(value: object) -> tuple[str, ...]:
    names = list_of(value, text, what="a list of environment names")
    if not names:
        raise FieldTypeError(value, "a list of environment names")
    return names


def _genome(value: object) -> tuple[float, ...]:
    genes = list_of(value, number)
    if len(genes) != GENOME_LENGTH:
        raise FieldTypeError(value, f"a list of {GENOME_LENGTH} numbers")
    return genes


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
        reader = _fields(data)
        event = cls._from_fields(reader)
        return replace(event, time=reader.read("time", _iso_time))

    @classmethod
    def _from_fields(cls, f: Fields) -> Self:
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
    def _from_fields(cls, f: Fields) -> Self:
        version = f.whole("format_version", minimum=1) if f.has("format_version") else 1
        resumed = f.flag("resumed")
        common: dict[str, Any] = {"participant": f.text("participant"), "pid": f.whole("pid"),
                                  "host": f.text("host"), "resumed": resumed, "format_version": version}
        if resumed:
            return cls(**common, stage=f.optional("stage", lambda value: member(value, Stage)))
        return cls(**common, participant_number=f.whole("participant_number", minimum=1),
                   environment_order=f.read("environment_order", _environment_names),
                   order_mode=f.optional("order_mode", _order_mode),
                   synthetic=f.flag("synthetic", default=False),
                   config=f.table("config") if f.has("config") else None)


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
    def _from_fields(cls, f: Fields) -> Self:
        return cls(consent_text=f.text("consent_text"), consent_version=f.optional("consent_version", text))


@dataclass(frozen=True, kw_only=True)
class TutorialEnd(Event):
    KIND: ClassVar[str] = "tutorial_end"


@dataclass(frozen=True, kw_only=True)
class PracticeStart(Event):
    KIND: ClassVar[str] = "practice_start"
    time_limit_s: float

    @classmethod
    def _from_fields(cls, f: Fields) -> Self:
        return cls(time_limit_s=f.number("time_limit_s"))


@dataclass(frozen=True, kw_only=True)
class PracticeEnd(Event):
    KIND: ClassVar[str] = "practice_end"
    simulations: int

    @classmethod
    def _from_fields(cls, f: Fields) -> Self:
        return cls(simulations=f.whole("simulations"))


@dataclass(frozen=True, kw_only=True)
class EnvironmentStart(Event):
    KIND: ClassVar[str] = "environment_start"
    environment: str
    index: int
    budget: int

    @classmethod
    def _from_fields(cls, f: Fields) -> Self:
        return cls(environment=f.text("environment"), index=f.whole("index"), budget=f.whole("budget"))


@dataclass(frozen=True, kw_only=True)
class EnvironmentEnd(Event):
    KIND: ClassVar[str] = "environment_end"
    environment: str
    index: int
    simulations: int
    unused_budget: int

    @classmethod
    def _from_fields(cls, f: Fields) -> Self:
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
    def _from_fields(cls, f: Fields) -> Self:
        return cls(stage=f.member("stage", Stage), environment=f.optional("environment", text),
                   design=design_from_dict(f.raw("design")))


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
    def _from_fields(cls, f: Fields) -> Self:
        environment = f.text("environment")
        version = f.whole("version")
        design = design_from_dict(f.raw("design"))  # DesignError (a ValueError) names the design field
        genome: tuple[float, ...] = ()
        if f.has("genome"):
            try:
                genome = _genome(f.raw("genome"))
            except FieldTypeError:  # named, not shown: 53 numbers would fill the line
                raise f.problem("genome", f"not a list of {GENOME_LENGTH} numbers") from None
        result = ResultSummary.from_json(f.raw("result"))
        started_at, finished_at = f.read("started_at", _iso_time), f.read("finished_at", _iso_time)
        default_stage = Stage.PRACTICE if environment == PRACTICE_ENVIRONMENT else Stage.TASK
        stage = f.member("stage", Stage, choices=(Stage.PRACTICE, Stage.TASK)) if f.has("stage") else default_stage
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
    def _from_fields(cls, f: Fields) -> Self:
        return cls(stage=f.member("stage", Stage))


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
    def _from_fields(cls, f: Fields) -> Self:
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
