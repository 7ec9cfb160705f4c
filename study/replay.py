"""Replay scripts (participant actions as JSON) and the NO-UI protocol driver ``run_replay_headless``.

Script format (``data/replays/*.json``)::

    {"format": "evorobogami-replay", "format_version": 1,
     "participant": "synthetic-01", "synthetic": true,
     "description": "optional text",
     "practice": [{"set": {"num_legs": 6}}, {"simulate": true}],
     "environments": {"ground": [{"set": {"body_scale.x": 1.2}}, {"simulate": true}, {"load": 0}, ...],
                      "sine": [...], "valley": [...]},
     "expected": {"simulation_duration_s": 30.0, "fitness": {"ground": [0.08, ...], ...}}}

Steps: ``{"set": {allele path: value, ...}}`` applied in order (paths as in
``sim.design.allele_paths``), ``{"load": VERSION}`` (one of my earlier designs in
this environment), ``{"simulate": true}``. The session decides the environment
order, so steps are keyed by environment; after an environment's steps the
driver moves on to the next one (any budget left is forfeited). ``expected``
(optional) is the fitness each simulate step gave when the script was made, at
that duration; a replay at the same duration checks it.

``load_replay_script`` checks everything that does not depend on the study
config by a dry run from the neutral design (every path, value and load
version), so a bad script fails before anything is logged. The Textual app
replays the same scripts through Pilot (tui/); ``run_replay_headless`` drives a
``StudySession`` directly, for tests, data generation and benchmarks.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from evorobogami.sim.design import Design, neutral_design, set_allele
from evorobogami.sim.errors import DesignError
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ReplayScriptError, StudyError
from evorobogami.study.log import utc_now_iso
from evorobogami.study.participant import validate_participant_id
from evorobogami.study.protocol import PRACTICE_ENVIRONMENT, SimulationRecord, Stage, StudySession

from evorobogami.files import MIB, read_user_json

REPLAY_FORMAT = "evorobogami-replay"
REPLAY_FORMAT_VERSION = 1
STEP_KINDS = ("set", "load", "simulate")
_TOP_KEYS = {"format", "format_version", "participant", "synthetic", "description", "practice", "environments",
             "expected"}

SimulateFn = Callable[[Design, str, float], Mapping[str, Any]]


@dataclass(frozen=True)
class ReplayStep:
    """One action: "set" (``assignments``: path -> value, applied in order), "load" (``version``) or "simulate"."""

    kind: str
    assignments: tuple[tuple[str, Any], ...] = ()
    version: int | None = None

    def to_json(self) -> dict[str, Any]:
        if self.kind == "set":
            return {"set": dict(self.assignments)}
        if self.kind == "load":
            return {"load": self.version}
        return {"simulate": True}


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
        return sum(step.kind == "simulate" for step in steps)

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


# ---------------------------------------------------------------- loading and checking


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
    if data.get("format_version") != REPLAY_FORMAT_VERSION or isinstance(data.get("format_version"), bool):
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
    parsed = []
    for number, step in enumerate(steps, start=1):
        at = f"{where} step {number}"
        if not isinstance(step, dict) or len(step) != 1 or next(iter(step)) not in STEP_KINDS:
            raise ReplayScriptError(f"{at}: expected one of {{\"set\": {{...}}}}, {{\"load\": N}}, "
                                    f"{{\"simulate\": true}}, got {json.dumps(step)[:80]}")
        kind, value = next(iter(step.items()))
        if kind == "set":
            if not isinstance(value, dict) or not value:
                raise ReplayScriptError(f"{at}: 'set' needs an object of allele path -> value")
            parsed.append(ReplayStep("set", assignments=tuple(value.items())))
        elif kind == "load":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ReplayScriptError(f"{at}: 'load' needs a design version (0, 1, ...), got {value!r}")
            parsed.append(ReplayStep("load", version=value))
        else:
            if value is not True:
                raise ReplayScriptError(f"{at}: 'simulate' must be true, got {value!r}")
            parsed.append(ReplayStep("simulate"))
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
        if step.kind == "simulate":
            simulated.append(design)


def apply_step_to_design(step: ReplayStep, design: Design, earlier: list[Design]) -> Design:
    """The design after a set or load step (a simulate step leaves it as it is)."""
    if step.kind == "set":
        for path, value in step.assignments:
            design = set_allele(design, path, value)
    elif step.kind == "load":
        assert step.version is not None
        if step.version >= len(earlier):
            available = f"0-{len(earlier) - 1}" if earlier else "none yet"
            raise ReplayScriptError(f"'load' {step.version}: no such earlier design (available: {available})")
        design = earlier[step.version]
    return design


def _with_expected(script: ReplayScript, expected: Any) -> ReplayScript:
    if not isinstance(expected, dict) or set(expected) != {"simulation_duration_s", "fitness"}:
        raise ReplayScriptError("'expected' must be {\"simulation_duration_s\": S, \"fitness\": {env: [...]}}")
    duration = expected["simulation_duration_s"]
    if isinstance(duration, bool) or not isinstance(duration, int | float) or not duration > 0:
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
            if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
                raise ReplayScriptError(f"expected.fitness.{env}: {value!r} is not a number or null")
        parsed[env] = tuple(None if v is None else float(v) for v in values)
    return dataclasses.replace(script, expected_fitness=parsed, expected_duration_s=float(duration))


def save_replay_script(script: ReplayScript, path: str | Path) -> None:
    """Write a script as JSON with one step per line (easy to read and diff)."""
    data = script.to_json()

    def steps(items: list[dict[str, Any]], indent: str) -> str:
        if not items:
            return "[]"
        return "[\n" + ",\n".join(indent + "  " + json.dumps(item) for item in items) + "\n" + indent + "]"

    lines = []
    for key, value in data.items():
        if key == "practice":
            text = steps(value, " ")
        elif key == "environments":
            text = "{\n" + ",\n".join(f"  {json.dumps(env)}: {steps(items, '  ')}" for env, items in value.items())
            text += "\n }"
        elif key == "expected":
            fitness = ",\n".join(f"   {json.dumps(env)}: {json.dumps(v)}" for env, v in value["fitness"].items())
            text = (f'{{"simulation_duration_s": {json.dumps(value["simulation_duration_s"])}, "fitness": {{\n'
                    f"{fitness}\n }}}}")
        else:
            text = json.dumps(value)
        lines.append(f" {json.dumps(key)}: {text}")
    Path(path).write_text("{\n" + ",\n".join(lines) + "\n}\n", encoding="utf-8")


# ---------------------------------------------------------------- the no-UI driver


def simulate_summary(design: Design, environment: str, duration_s: float) -> dict[str, Any]:
    """The real simulator, as a SimulateFn: ``sim.simulate(...).summary()``."""
    from evorobogami.sim.simulate import simulate

    return simulate(design, environment, duration_s=duration_s).summary()


@dataclass
class ReplayReport:
    participant: str
    resumed: bool
    simulations: int = 0
    fitness: dict[str, list[float | None]] = field(default_factory=dict)
    mismatches: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def run_replay_headless(
    script: ReplayScript,
    config: StudyConfig,
    simulate_fn: SimulateFn | None = None,
    *,
    on_record: Callable[[SimulationRecord], None] | None = None,
) -> ReplayReport:
    """Drive a StudySession through the whole protocol from a script, with NO UI.

    Runs with ``min_seconds_between_simulations = 0``. A participant who was
    interrupted resumes: the steps up to their last saved simulation in the
    current environment are skipped and the rest replayed from that design, so
    the log ends up as if the run had never stopped. ``on_record`` is called
    after each saved (fsynced) simulation.
    """
    simulate_fn = simulate_fn or simulate_summary
    config = dataclasses.replace(config, min_seconds_between_simulations=0.0)
    check_script_fits(script, config)
    session = StudySession.open(config, script.participant, synthetic=script.synthetic)
    report = ReplayReport(participant=script.participant, resumed=session.stage is not Stage.WELCOME,
                          warnings=list(session.warnings))
    try:
        if session.stage is Stage.WELCOME:
            session.accept_consent()
        if session.stage is Stage.TUTORIAL:
            session.finish_tutorial()
        if session.stage is Stage.PRACTICE:
            _run_phase(session, script.practice, simulate_fn, config, report, on_record)
            session.finish_practice()
        while session.stage is Stage.TASK:
            env = session.current_environment
            assert env is not None
            _run_phase(session, script.environments[env], simulate_fn, config, report, on_record)
            session.next_environment()
        check_expected(script, config, report)
    finally:
        session.close()
    return report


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


def steps_after_simulations(steps: tuple[ReplayStep, ...], done: int) -> tuple[ReplayStep, ...]:
    """The steps still to run when ``done`` of the phase's simulations are already in the log.

    Resuming skips everything up to and including the ``done``-th simulate step:
    the design those steps built is the last saved one.
    """
    if done == 0:
        return steps
    simulated = 0
    for index, step in enumerate(steps):
        if step.kind == "simulate":
            simulated += 1
            if simulated == done:
                return steps[index + 1 :]
    return ()


def _run_phase(
    session: StudySession,
    steps: tuple[ReplayStep, ...],
    simulate_fn: SimulateFn,
    config: StudyConfig,
    report: ReplayReport,
    on_record: Callable[[SimulationRecord], None] | None,
) -> None:
    env = session.current_environment
    assert env is not None
    history = session.history(env)
    done = len(history)
    design = history[-1].design if history else neutral_design()
    for step in steps_after_simulations(steps, done):
        if step.kind == "simulate":
            started_at = utc_now_iso()
            summary = dict(simulate_fn(design, env, config.simulation_duration_s))
            record = session.record_simulation(design, summary, started_at, utc_now_iso())
            report.simulations += 1
            if on_record is not None:
                on_record(record)
        else:
            design = apply_step_to_design(step, design, [r.design for r in session.history(env)])
            session.set_design(design)
    report.fitness[env] = [record.fitness for record in session.history(env)]


def check_expected(script: ReplayScript, config: StudyConfig, report: ReplayReport) -> None:
    """Add to ``report.mismatches`` every fitness that differs from the script's ``expected`` (same duration only)."""
    if script.expected_duration_s is None or not math.isclose(script.expected_duration_s, config.simulation_duration_s):
        return
    for env, expected in script.expected_fitness.items():
        got = report.fitness.get(env, [])
        for version, (want, have) in enumerate(zip(expected, got, strict=False)):
            same = (want is None and have is None) or (
                want is not None and have is not None and math.isclose(want, have, rel_tol=1e-9, abs_tol=1e-12)
            )
            if not same:
                report.mismatches.append(f"{env} version {version}: expected fitness {want}, got {have}")

