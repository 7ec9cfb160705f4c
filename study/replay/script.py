"""The replay script: its steps (a union of three frozen step types), the script, and loading with every check.

The format is described in ``study.replay``'s docstring (and the reference);
``load_replay_script`` checks everything that does not depend on the study
config by a dry run from the neutral design, so a bad script fails before
anything is logged.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeAlias

from evorobogami.fields import is_number, is_whole
from evorobogami.files import MIB, read_user_json
from evorobogami.sim.design import Design, neutral_design, set_allele
from evorobogami.sim.errors import DesignError
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ReplayScriptError, StudyError
from evorobogami.study.events import PRACTICE_ENVIRONMENT
from evorobogami.study.participant import validate_participant_id

REPLAY_FORMAT = "evorobogami-replay"
REPLAY_FORMAT_VERSION = 1
_TOP_KEYS = {"format", "format_version", "participant", "synthetic", "description", "practice", "environments",
             "expected"}


@dataclass(frozen=True)
class SetStep:
    """``{"set": {path: value, ...}}``: set alleles in order (``assignments``: (allele path, value) pairs)."""

    kind: ClassVar[Literal["set"]] = "set"
    assignments: tuple[tuple[str, Any], ...]

    def to_json(self) -> dict[str, dict[str, Any]]:
        return {"set": dict(self.assignments)}


@dataclass(frozen=True)
class LoadStep:
    """``{"load": VERSION}``: make an earlier design of this environment (0, 1, ...) the current one."""

    kind: ClassVar[Literal["load"]] = "load"
    version: int

    def to_json(self) -> dict[str, int]:
        return {"load": self.version}


@dataclass(frozen=True)
class SimulateStep:
    """``{"simulate": true}``: simulate the current design (and save it)."""

    kind: ClassVar[Literal["simulate"]] = "simulate"

    def to_json(self) -> dict[str, bool]:
        return {"simulate": True}


ReplayStep: TypeAlias = SetStep | LoadStep | SimulateStep
STEP_KINDS = tuple(step.kind for step in (SetStep, LoadStep, SimulateStep))


@dataclass(frozen=True)
class ReplayScript:
    participant: str
    synthetic: bool
    practice: tuple[ReplayStep, ...]
    environments: dict[str, tuple[ReplayStep, ...]]
    description: str = ""
    expected_fitness: dict[str, tuple[float | None, ...]] = field(default_factory=dict)
    expected_duration_s: float | None = None
    source: Path | None = None

    def simulations(self, environment: str) -> int:
        steps = self.practice if environment == PRACTICE_ENVIRONMENT else self.environments.get(environment, ())
        return sum(isinstance(step, SimulateStep) for step in steps)

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "format": REPLAY_FORMAT, "format_version": REPLAY_FORMAT_VERSION,
            "participant": self.participant, "synthetic": self.synthetic,
        }
        if self.description:
            data["description"] = self.description
        data["practice"] = [step.to_json() for step in self.practice]
        data["environments"] = {env: [step.to_json() for step in steps] for env, steps in self.environments.items()}
        if self.expected_fitness:
            data["expected"] = {"simulation_duration_s": self.expected_duration_s,
                                "fitness": {env: list(values) for env, values in self.expected_fitness.items()}}
        return data


def load_replay_script(path: str | Path) -> ReplayScript:
    """Read and check a replay script; every problem is a ReplayScriptError naming the file and the step."""
    path = Path(path)
    data = read_user_json(path, what="replay script", max_bytes=MIB, error=ReplayScriptError)
    try:
        return dataclasses.replace(replay_script_from_dict(data), source=path)
    except ReplayScriptError as exc:
        raise ReplayScriptError(f"replay script {path}: {exc}") from exc


def replay_script_from_dict(data: Any) -> ReplayScript:
    from evorobogami.sim.environments import TASK_ENVIRONMENTS

    if not isinstance(data, dict):
        raise ReplayScriptError("expected a JSON object")
    unknown = sorted(data.keys() - _TOP_KEYS)
    if unknown:
        raise ReplayScriptError(f"unknown key '{unknown[0]}' (allowed: {', '.join(sorted(_TOP_KEYS))})")
    if data.get("format") != REPLAY_FORMAT:
        raise ReplayScriptError(f"'format' must be {REPLAY_FORMAT!r}, got {data.get('format')!r}")
    if not is_whole(data.get("format_version")) or data.get("format_version") != REPLAY_FORMAT_VERSION:
        raise ReplayScriptError(f"'format_version' {data.get('format_version')!r} is not supported (allowed: 1)")
    try:
        participant = validate_participant_id(data.get("participant"))
    except StudyError as exc:
        raise ReplayScriptError(f"'participant': {exc}") from None
    synthetic = data.get("synthetic", False)
    if not isinstance(synthetic, bool):
        raise ReplayScriptError(f"'synthetic' must be true or false, got {synthetic!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ReplayScriptError("'description' must be text")
    practice = _parse_steps(data.get("practice", []), "practice")
    environments_data = data.get("environments")
    if not isinstance(environments_data, dict) or not environments_data:
        raise ReplayScriptError("'environments' must be an object of environment name -> list of steps")
    environments = {}
    for env, steps in environments_data.items():
        if env not in TASK_ENVIRONMENTS:
            raise ReplayScriptError(f"environments: unknown task environment {env!r} (allowed: "
                                    f"{', '.join(TASK_ENVIRONMENTS)})")
        environments[env] = _parse_steps(steps, f"environments.{env}")
    script = ReplayScript(participant=participant, synthetic=synthetic, practice=practice,
                          environments=environments, description=description)
    if "expected" in data:
        script = _with_expected(script, data["expected"])
    return script


def _parse_steps(steps: Any, where: str) -> tuple[ReplayStep, ...]:
    if not isinstance(steps, list):
        raise ReplayScriptError(f"{where}: expected a list of steps, got {type(steps).__name__}")
    parsed: list[ReplayStep] = []
    for number, step in enumerate(steps, start=1):
        at = f"{where} step {number}"
        if not isinstance(step, dict) or len(step) != 1 or next(iter(step)) not in STEP_KINDS:
            raise ReplayScriptError(f"{at}: expected one of {{\"set\": {{...}}}}, {{\"load\": N}}, "
                                    f"{{\"simulate\": true}}, got {json.dumps(step)[:80]}")
        kind, value = next(iter(step.items()))
        if kind == "set":
            if not isinstance(value, dict) or not value:
                raise ReplayScriptError(f"{at}: 'set' needs an object of allele path -> value")
            parsed.append(SetStep(assignments=tuple(value.items())))
        elif kind == "load":
            if not is_whole(value) or value < 0:
                raise ReplayScriptError(f"{at}: 'load' needs a design version (0, 1, ...), got {value!r}")
            parsed.append(LoadStep(version=value))
        else:
            if value is not True:
                raise ReplayScriptError(f"{at}: 'simulate' must be true, got {value!r}")
            parsed.append(SimulateStep())
    _dry_run(parsed, where)
    return tuple(parsed)


def _dry_run(steps: list[ReplayStep], where: str) -> None:
    """Apply the steps to designs only, so a bad path, value or load fails at load time."""
    design = neutral_design()
    simulated: list[Design] = []
    for number, step in enumerate(steps, start=1):
        try:
            design = apply_step_to_design(step, design, simulated)
        except (DesignError, ReplayScriptError) as exc:
            raise ReplayScriptError(f"{where} step {number}: {exc}") from None
        if isinstance(step, SimulateStep):
            simulated.append(design)


def apply_step_to_design(step: ReplayStep, design: Design, earlier: list[Design]) -> Design:
    """The design after a set or load step (a simulate step leaves it as it is)."""
    match step:
        case SetStep(assignments=assignments):
            for path, value in assignments:
                design = set_allele(design, path, value)
        case LoadStep(version=version):
            if version >= len(earlier):
                available = f"0-{len(earlier) - 1}" if earlier else "none yet"
                raise ReplayScriptError(f"'load' {version}: no such earlier design (available: {available})")
            design = earlier[version]
    return design


def _with_expected(script: ReplayScript, expected: Any) -> ReplayScript:
    if not isinstance(expected, dict) or set(expected) != {"simulation_duration_s", "fitness"}:
        raise ReplayScriptError("'expected' must be {\"simulation_duration_s\": S, \"fitness\": {env: [...]}}")
    duration = expected["simulation_duration_s"]
    if not is_number(duration, finite=False) or not duration > 0:
        raise ReplayScriptError(f"expected.simulation_duration_s must be a positive number, got {duration!r}")
    fitness = expected["fitness"]
    if not isinstance(fitness, dict):
        raise ReplayScriptError("expected.fitness must be an object of environment -> list of fitness values")
    parsed: dict[str, tuple[float | None, ...]] = {}
    for env, values in fitness.items():
        if env != PRACTICE_ENVIRONMENT and env not in script.environments:
            raise ReplayScriptError(f"expected.fitness: {env!r} has no steps in this script")
        count = script.simulations(env)
        if not isinstance(values, list) or len(values) != count:
            raise ReplayScriptError(f"expected.fitness.{env}: expected a list of {count} values (one per simulate)")
        for value in values:
            if value is not None and not is_number(value, finite=False):
                raise ReplayScriptError(f"expected.fitness.{env}: {value!r} is not a number or null")
        parsed[env] = tuple(None if v is None else float(v) for v in values)
    return dataclasses.replace(script, expected_fitness=parsed, expected_duration_s=float(duration))


def check_script_fits(script: ReplayScript, config: StudyConfig) -> None:
    """ReplayScriptError unless the script has steps for every environment of the config, within budget."""
    missing = [env for env in config.environments if env not in script.environments]
    if missing:
        raise ReplayScriptError(f"replay script for {script.participant} has no steps for environment {missing[0]!r}")
    for env in config.environments:
        if script.simulations(env) > config.simulations_per_environment:
            raise ReplayScriptError(
                f"replay script for {script.participant}: {script.simulations(env)} simulate steps in {env}, "
                f"more than the budget of {config.simulations_per_environment}"
            )
