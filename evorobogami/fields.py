"""Typed values out of a decoded JSON or TOML document: the one place that knows what each JSON type is.

``json`` and ``tomllib`` hand back ``Any``, and their types are not Python's:
``True`` is an ``int`` to ``isinstance``, ``NaN`` and ``Infinity`` parse as
floats. Every file format's reader asks these functions for the type it wants
(a whole number that is not a bool, a finite number, text, an enum member, a
list of one of those) and gets the value typed, so ``dict[str, Any]`` stays
inside the readers.

A value of the wrong type raises ``FieldTypeError``, which says what was
expected but not where: the reader knows the field and the file, and raises
its own error (``EventError``, ``ConfigError``, ``RunDirectoryError``...) with
the one line its users and tests know. ``Fields`` does that for the common
case, a mapping whose fields are read by name with one message form.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from enum import Enum
from typing import Any, TypeGuard, TypeVar

E = TypeVar("E", bound=Enum)
T = TypeVar("T")


class FieldTypeError(ValueError):
    """``value`` is not ``expected`` (a phrase such as "a whole number of at least 1"); the reader names the field."""

    def __init__(self, value: object, expected: str) -> None:
        super().__init__(f"{shown(value)} is not {expected}")
        self.value = value
        self.expected = expected


def shown(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for a message (a damaged genome or table can be long)."""
    written = repr(value)
    return written if len(written) <= limit else written[: limit - 3] + "..."


def is_whole(value: object) -> TypeGuard[int]:
    """A JSON whole number: an int that is not a bool."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: object, *, finite: bool = True) -> TypeGuard[int | float]:
    """A JSON number (not a bool); ``finite``: not NaN or an infinity either (Python's json reads both)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return not finite or math.isfinite(value)


def whole(value: object, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as a whole number within the bounds given."""
    if not is_whole(value) or (minimum is not None and value < minimum):
        raise FieldTypeError(value, "a whole number" if minimum is None else f"a whole number of at least {minimum}")
    if maximum is not None and value > maximum:
        raise FieldTypeError(value, f"a whole number of at most {maximum}")
    return value


def number(value: object, *, finite: bool = True) -> float:
    """``value`` as a float; ``finite``: NaN and the infinities are refused."""
    if not is_number(value, finite=finite):
        raise FieldTypeError(value, "a number")
    return float(value)


def text(value: object) -> str:
    if not isinstance(value, str):
        raise FieldTypeError(value, "text")
    return value


def flag(value: object) -> bool:
    if not isinstance(value, bool):
        raise FieldTypeError(value, "true or false")
    return value


def member(value: object, enum: type[E], *, choices: tuple[E, ...] | None = None,
           show: Callable[[str], str] = str) -> E:
    """The member of a string-valued ``enum`` (or of ``choices``, some of its members) whose value is ``value``.

    ``show`` writes each allowed value in the message (``repr`` to quote them).
    """
    allowed = tuple(enum) if choices is None else choices
    for known in allowed:
        if known.value == value:
            return known
    raise FieldTypeError(value, f"one of {', '.join(show(str(known.value)) for known in allowed)}")


def list_of(value: object, read: Callable[[object], T], *, what: str = "a list") -> tuple[T, ...]:
    """``value`` as a tuple, each item read by ``read``; ``what`` names the list in the message."""
    if not isinstance(value, list):
        raise FieldTypeError(value, what)
    try:
        return tuple(read(item) for item in value)
    except FieldTypeError:
        raise FieldTypeError(value, what) from None


def table(value: object) -> dict[str, Any]:
    """``value`` as a JSON object / TOML table (its values still to be read)."""
    if not isinstance(value, dict):
        raise FieldTypeError(value, "an object")
    return value


class Fields:
    """The named fields of one decoded object, each read by the functions above.

    Every problem becomes ``error(line)`` with ``line`` = ``"{label} 'name': VALUE is not EXPECTED"`` (and
    ``missing`` formatted with the name for a field that is not there), so one reader's messages share one form.
    """

    def __init__(self, data: Mapping[str, Any], error: Callable[[str], Exception], *, label: str = "field",
                 missing: str = "{label} '{name}': missing") -> None:
        self._data = data
        self._error = error
        self._label = label
        self._missing = missing

    def has(self, name: str) -> bool:
        return name in self._data

    def raw(self, name: str) -> Any:
        if name not in self._data:
            raise self._error(self._missing.format(label=self._label, name=name))
        return self._data[name]

    def read(self, name: str, read: Callable[[object], T]) -> T:
        """The field read by ``read`` (one of this module's functions, or the reader's own raising FieldTypeError)."""
        try:
            return read(self.raw(name))
        except FieldTypeError as exc:
            raise self.problem(name, str(exc)) from None

    def problem(self, name: str, problem: str) -> Exception:
        """The reader's error for ``problem`` with field ``name`` (for checks beyond this class's own)."""
        return self._error(f"{self._label} '{name}': {problem}")

    def whole(self, name: str, *, minimum: int | None = 0, maximum: int | None = None) -> int:
        """A whole number (by default at least 0: the counts, indices and versions a record holds)."""
        return self.read(name, lambda value: whole(value, minimum=minimum, maximum=maximum))

    def number(self, name: str, *, finite: bool = True) -> float:
        return self.read(name, lambda value: number(value, finite=finite))

    def text(self, name: str) -> str:
        return self.read(name, text)

    def flag(self, name: str, default: bool | None = None) -> bool:
        if default is not None and name not in self._data:
            return default
        return self.read(name, flag)

    def member(self, name: str, enum: type[E], *, choices: tuple[E, ...] | None = None,
               show: Callable[[str], str] = str) -> E:
        return self.read(name, lambda value: member(value, enum, choices=choices, show=show))

    def optional(self, name: str, read: Callable[[object], T]) -> T | None:
        """None where the field is absent or null, else the field read by ``read``."""
        return None if self._data.get(name) is None else self.read(name, read)

    def table(self, name: str) -> dict[str, Any]:
        return self.read(name, table)
