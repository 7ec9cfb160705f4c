"""``ResultSummary``: what is kept of a simulation's ``Result`` (no trajectory), with its JSON form.

This is the form a result crosses package boundaries in: the study's capture
log stores ``to_json()``, the app and the export read it back with
``from_json``. Not-a-number (a failed evaluation's fitness) is None here and
null in JSON, so the JSON is strict.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, Any

from evorobogami.fields import Fields, FieldTypeError, is_number
from evorobogami.files import nan_to_none

if TYPE_CHECKING:
    from evorobogami.sim.simulation import Result

_NUMBERS = ("fitness", "dx", "dy")


class EndReason(StrEnum):
    """Why a simulation ended; the value is what a result's JSON holds under "reason"."""

    COMPLETED = "completed"  # it ran its whole duration
    FELL_OFF = "fell_off"  # the body fell off an edge and the run ended there
    UNSTABLE = "unstable"  # the state stopped being finite or exploded: a failed run, no fitness


class EndsByReason:
    """``fell_off`` and ``failed`` derived from ``reason``, so that no result can say it fell off and completed.

    Shared by every record of a simulation's end (``ResultSummary``, ``Result``, evolution's ``Evaluation``).
    """

    __slots__ = ()
    reason: EndReason

    @property
    def fell_off(self) -> bool:
        return self.reason is EndReason.FELL_OFF

    @property
    def failed(self) -> bool:
        return self.reason is EndReason.UNSTABLE


@dataclass(frozen=True, slots=True)
class ResultSummary(EndsByReason):
    """A simulation's outcome. fitness, dx, dy in metres (None: not finite, a failed run); times in seconds.

    ``fell_off`` and ``failed`` follow from ``reason``; the JSON keeps both flags
    (the format is unchanged) and ``from_json`` checks they agree with it.
    """

    env: str
    fitness: float | None
    dx: float | None
    dy: float | None
    reason: EndReason
    sim_seconds: float
    wall_seconds: float

    @classmethod
    def of(cls, result: Result) -> ResultSummary:
        return cls(
            env=result.env, fitness=nan_to_none(result.fitness), dx=nan_to_none(result.dx), dy=nan_to_none(result.dy),
            reason=EndReason(result.reason), sim_seconds=float(result.sim_seconds),
            wall_seconds=float(result.wall_seconds),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "env": self.env, "fitness": self.fitness, "dx": self.dx, "dy": self.dy, "fell_off": self.fell_off,
            "failed": self.failed, "reason": self.reason.value, "sim_seconds": self.sim_seconds,
            "wall_seconds": self.wall_seconds,
        }

    @classmethod
    def from_json(cls, data: Any) -> ResultSummary:
        """The summary a ``to_json`` wrote; ValueError naming the field for anything else (e.g. fitness "high")."""
        if not isinstance(data, dict):
            raise ValueError(f"result: expected an object, got {type(data).__name__}")
        f = Fields(data, ValueError, label="result field")
        numbers = {name: f.read(name, _number_or_null) for name in _NUMBERS}
        reason = f.member("reason", EndReason, show=repr)
        summary = cls(env=f.text("env"), **numbers, reason=reason, sim_seconds=f.read("sim_seconds", _seconds),
                      wall_seconds=f.read("wall_seconds", _seconds))
        for name, derived in (("fell_off", summary.fell_off), ("failed", summary.failed)):
            if f.flag(name) != derived:
                raise f.problem(name, f"{data[name]!r} does not agree with reason {reason.value!r}")
        return summary


def _number_or_null(value: object) -> float | None:
    if value is None:
        return None
    if not is_number(value):
        raise FieldTypeError(value, "a number (or null for a failed run)")
    return float(value)


def _seconds(value: object) -> float:
    if not is_number(value) or value < 0:
        raise FieldTypeError(value, "a number of seconds")
    return float(value)
