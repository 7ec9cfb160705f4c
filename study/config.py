"""The study config: a TOML file of flat keys, with ``data/study.toml`` as the embedded default.

A config file given by the researcher only needs the keys it changes; the
others come from the default. Every value is checked here, and a bad file,
unknown key or wrong type is a ``ConfigError`` whose message names the key.
Relative ``data_dir`` paths are relative to the current folder (as ``--data``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from evorobogami import data_file
from evorobogami.fields import FieldTypeError, flag, member, number, shown, text, whole
from evorobogami.files import MIB, read_user_toml
from evorobogami.study.errors import ConfigError
from evorobogami.study.order import OrderMode

DEFAULT_CONFIG_PATH = data_file("study.toml")
ORDER_MODES = tuple(mode.value for mode in OrderMode)
# Where `evorobogami serve` takes the participant ID from (the SSH app always asks, or takes --participant).
PARTICIPANT_ID_SOURCES = ("typed", "signed_link", "url_parameter")
MAX_PARTICIPANTS_AT_ONCE = 1000
MAX_CONFIG_FILE_BYTES = MIB  # a config is a few KB (the consent text included); refuse more before reading it
# The ranges a study can sensibly use (docs/study/config.md states them): wide enough for any
# real study, narrow enough that a typo (an extra zero, 1e308) is refused instead of logged as the plan.
MAX_SIMULATIONS_PER_ENVIRONMENT = 1000
MAX_PRACTICE_TIME_LIMIT_S = 4 * 3600.0
MAX_SECONDS_BETWEEN_SIMULATIONS = 3600.0
MAX_SIMULATION_DURATION_S = 600.0
MAX_SEED = 2**32 - 1


@dataclass(frozen=True)
class StudyConfig:
    consent_text: str
    # Which consent form this is, as the ethics approval names it; logged with each participant's consent.
    consent_version: str
    environments: tuple[str, ...]
    order_mode: OrderMode
    simulations_per_environment: int
    practice_enabled: bool
    practice_time_limit_s: float
    min_seconds_between_simulations: float
    simulation_duration_s: float
    seed: int
    data_dir: Path
    # The online study (`evorobogami serve`, docs/study/online.md).
    participant_id_from: str
    participant_url_parameter: str
    completion_code: str
    completion_url: str
    max_participants_at_once: int

    def to_json(self) -> dict[str, Any]:
        """JSON-ready values (for the capture log)."""
        data = asdict(self)
        data["environments"] = list(self.environments)
        data["data_dir"] = str(self.data_dir)
        data["order_mode"] = self.order_mode.value
        return data


CONFIG_KEYS = tuple(f.name for f in fields(StudyConfig))


def load_config(path: str | Path | None = None, *, overrides: Mapping[str, Any] | None = None) -> StudyConfig:
    """Read a study config (None: the embedded default), then apply ``overrides`` (key -> value)."""
    values = _read_toml(DEFAULT_CONFIG_PATH)
    source = str(DEFAULT_CONFIG_PATH)
    if path is not None:
        source = str(path)
        values.update(_read_toml(Path(path)))
    parsed = {key: _parse_value(key, value, source) for key, value in values.items()}
    for key, value in (overrides or {}).items():
        parsed[key] = _parse_value(key, value, "override")
    missing = [key for key in CONFIG_KEYS if key not in parsed]
    if missing:
        raise ConfigError(f"study config {source}: key '{missing[0]}' is missing")
    return StudyConfig(**parsed)


def _read_toml(path: Path) -> dict[str, Any]:
    return read_user_toml(path, what="study config", max_bytes=MAX_CONFIG_FILE_BYTES, error=ConfigError)


def _parse_value(key: str, value: Any, source: str) -> Any:
    if key not in _PARSERS:
        raise ConfigError(f"study config {source}: unknown key '{key}' (allowed: {', '.join(CONFIG_KEYS)})")
    try:
        return _PARSERS[key](value)
    except FieldTypeError as exc:
        raise ConfigError(f"study config {source}: key '{key}' must be {exc.expected}, got {shown(value)}") from None
    except _BadValueError as exc:
        raise ConfigError(f"study config {source}: key '{key}' {exc}") from None


class _BadValueError(Exception):
    """A value of the right type that is still wrong (an unknown environment, one listed twice); says why."""


def _integer(low: int, high: int) -> Callable[[Any], int]:
    def parse(value: Any) -> int:
        number = whole(value)
        if not low <= number <= high:
            raise FieldTypeError(value, f"a whole number in [{low}, {high}]")
        return number

    return parse


def _number(low: float, high: float, *, low_open: bool = False) -> Callable[[Any], float]:
    def parse(value: Any) -> float:
        parsed = number(value)
        if (parsed <= low if low_open else parsed < low) or parsed > high:
            raise FieldTypeError(value, f"in {'(' if low_open else '['}{low:g}, {high:g}]")
        return parsed

    return parse


def _nonempty(value: Any) -> str:
    stripped = text(value).strip()
    if not stripped:
        raise _BadValueError("must not be empty")
    return stripped


# Each key's parser has its own name: docs/hooks/reference.py describes the allowed values by that name.
def _boolean(value: Any) -> bool:
    return flag(value)


def _consent(value: Any) -> str:
    return _nonempty(value)


def _consent_version(value: Any) -> str:
    label = text(value).strip()
    if not label or len(label) > 64 or not label.isprintable():
        raise FieldTypeError(value, "a short label on one line (1-64 characters)")
    return label


def _order_mode(value: Any) -> OrderMode:
    return member(value, OrderMode)


def _environments(value: Any) -> tuple[str, ...]:
    from evorobogami.sim.environments import TASK_ENVIRONMENTS

    if isinstance(value, str) or not isinstance(value, list | tuple) or not value:
        raise FieldTypeError(value, "a non-empty list of environment names")
    for name in value:
        if name not in TASK_ENVIRONMENTS:
            allowed = ", ".join(TASK_ENVIRONMENTS)
            raise _BadValueError(f"has unknown task environment {shown(name)} (allowed: {allowed})")
    if len(set(value)) != len(value):
        raise _BadValueError(f"lists an environment twice: {shown(value)}")
    return tuple(value)


def _data_dir(value: Any) -> Path:
    if isinstance(value, Path):
        return value
    _nonempty(value)
    return Path(value)  # as written: the check strips, the path does not


def _participant_id_from(value: Any) -> str:
    if not isinstance(value, str) or value not in PARTICIPANT_ID_SOURCES:
        raise FieldTypeError(value, f"one of {', '.join(PARTICIPANT_ID_SOURCES)}")
    return value


def _url_parameter(value: Any) -> str:
    name = text(value)
    if not 1 <= len(name) <= 64 or not all(ch.isascii() and (ch.isalnum() or ch in "-_") for ch in name):
        raise FieldTypeError(value, "a URL parameter name (1-64 ASCII letters, digits, - and _)")
    return name


def _completion_code(value: Any) -> str:
    code = text(value).strip()
    if len(code) > 64 or not code.isprintable():
        raise FieldTypeError(value, "a code on one line (at most 64 characters; empty: none)")
    return code


def _completion_url(value: Any) -> str:
    from urllib.parse import urlsplit

    address = text(value).strip()
    if not address:
        return address
    parts = urlsplit(address)
    if parts.scheme not in ("https", "http") or not parts.netloc or len(address) > 2000 or not address.isprintable() \
            or " " in address:
        raise FieldTypeError(value, "an http:// or https:// address (empty: none)")
    return address


_PARSERS: dict[str, Callable[[Any], Any]] = {
    "consent_text": _consent,
    "consent_version": _consent_version,
    "environments": _environments,
    "order_mode": _order_mode,
    "simulations_per_environment": _integer(1, MAX_SIMULATIONS_PER_ENVIRONMENT),
    "practice_enabled": _boolean,
    "practice_time_limit_s": _number(0.0, MAX_PRACTICE_TIME_LIMIT_S),
    "min_seconds_between_simulations": _number(0.0, MAX_SECONDS_BETWEEN_SIMULATIONS),
    "simulation_duration_s": _number(0.0, MAX_SIMULATION_DURATION_S, low_open=True),
    "seed": _integer(0, MAX_SEED),
    "data_dir": _data_dir,
    "participant_id_from": _participant_id_from,
    "participant_url_parameter": _url_parameter,
    "completion_code": _completion_code,
    "completion_url": _completion_url,
    "max_participants_at_once": _integer(1, MAX_PARTICIPANTS_AT_ONCE),
}
