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
version), so a bad script fails before anything is logged.

One driver, ``drive_replay``, walks a script (the stages, the resume rule, the
report) through a small ``ReplayActions`` interface with two implementations:
``SessionActions`` here calls the ``StudySession`` directly
(``run_replay_headless``: tests, data generation, benchmarks), and tui/replay.py
presses the real app's controls through Textual's Pilot. What is saved and
reported is therefore the same by construction; only the number of
``design_edit`` events differs (the app logs an edit when the participant
pauses, the session actions once per ``set`` step).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from evorobogami.files import MIB, read_user_json
from evorobogami.sim.design import Design, neutral_design, set_allele
from evorobogami.sim.errors import DesignError
from evorobogami.sim.summary import ResultSummary
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ReplayScriptError, StudyError
from evorobogami.study.log import utc_now_iso
from evorobogami.study.participant import validate_participant_id
from evorobogami.study.protocol import PRACTICE_ENVIRONMENT, SimulationRecord, Stage, StudySession

REPLAY_FORMAT = "evorobogami-replay"
REPLAY_FORMAT_VERSION = 1
STEP_KINDS = ("set", "load", "simulate")
_TOP_KEYS = {"format", "format_version", "participant", "synthetic", "description", "practice", "environments",
             "expected"}

SimulateFn = Callable[[Design, str, float], ResultSummary]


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


# ---------------------------------------------------------------- the driver


class ReplayActions(Protocol):
    """How the replay driver acts on the study: ``SessionActions`` calls the session, tui.replay presses the app's
    controls through Pilot. The driver decides what to do; an implementation only does it and waits until done."""

    @property
    def session(self) -> StudySession:
        """The participant's open session (after ``start``)."""
        ...

    async def start(self) -> bool:
        """Open the participant's session (giving consent if it asks for it); True if it resumed an earlier one."""
        ...

    def current_design(self) -> Design:
        """The design being edited now."""
        ...

    async def finish_tutorial(self) -> None: ...

    async def show_design(self, design: Design, version: int | None) -> None:
        """Make ``design`` the one being edited (``version``: it is that earlier design here, so load it)."""
        ...

    async def set_alleles(self, assignments: tuple[tuple[str, Any], ...]) -> None: ...

    async def load(self, version: int) -> None: ...

    async def simulate(self) -> SimulationRecord:
        """Simulate the current design; return its record once it is saved (fsynced)."""
        ...

    async def move_on(self) -> None:
        """Leave the practice or the current environment (confirming if asked)."""
        ...

    async def finish(self) -> None:
        """The study is finished: leave (close the finish screen)."""
        ...


async def drive_replay(
    script: ReplayScript,
    config: StudyConfig,
    actions: ReplayActions,
    *,
    on_record: Callable[[SimulationRecord], None] | None = None,
) -> ReplayReport:
    """Walk the protocol from ``script`` through ``actions``; the one walker for both ways of acting.

    A participant who was interrupted resumes: the steps up to their last saved simulation in the current
    environment are skipped and the rest replayed from that design, so the log ends up as if the run had
    never stopped. Each simulation's design is checked against the script's. ``on_record`` is called after
    each saved (fsynced) simulation.
    """
    resumed = await actions.start()
    session = actions.session
    report = ReplayReport(participant=script.participant, resumed=resumed, warnings=list(session.warnings))
    if session.stage is Stage.TUTORIAL:
        await actions.finish_tutorial()
    if session.stage is Stage.PRACTICE:
        await _run_phase(script, script.practice, actions, report, on_record)
        await actions.move_on()
    while session.stage is Stage.TASK:
        env = session.current_environment
        assert env is not None
        await _run_phase(script, script.environments[env], actions, report, on_record)
        await actions.move_on()
    await actions.finish()
    check_expected(script, config, report)
    return report


async def _run_phase(
    script: ReplayScript,
    steps: tuple[ReplayStep, ...],
    actions: ReplayActions,
    report: ReplayReport,
    on_record: Callable[[SimulationRecord], None] | None,
) -> None:
    session = actions.session
    env = session.current_environment
    assert env is not None
    history = session.history(env)
    design = history[-1].design if history else neutral_design()
    if actions.current_design() != design:
        await actions.show_design(design, history[-1].version if history else None)
    for number, step in enumerate(steps_after_simulations(steps, len(history)), start=1):
        if step.kind == "simulate":
            record = await actions.simulate()
            if record.design != design:
                raise StudyError(f"replay {script.participant}: {env} v{record.version} simulated another design "
                                 "than the script's")
            report.simulations += 1
            if on_record is not None:
                on_record(record)
            continue
        design = apply_step_to_design(step, design, [r.design for r in session.history(env)])
        if step.kind == "set":
            await actions.set_alleles(step.assignments)
        else:
            assert step.version is not None
            await actions.load(step.version)
        if actions.current_design() != design:
            raise StudyError(f"replay {script.participant}: {env} step {number} left another design than the "
                             "script's")
    report.fitness[env] = [record.fitness for record in session.history(env)]


class SessionActions:
    """``ReplayActions`` on a StudySession directly, with no UI (tests, data generation, benchmarks)."""

    def __init__(self, script: ReplayScript, config: StudyConfig, simulate_fn: SimulateFn) -> None:
        self.script = script
        self.config = config
        self.simulate_fn = simulate_fn
        self._session: StudySession | None = None

    @property
    def session(self) -> StudySession:
        assert self._session is not None, "start() first"
        return self._session

    async def start(self) -> bool:
        self._session = StudySession.open(self.config, self.script.participant, synthetic=self.script.synthetic)
        resumed = self._session.stage is not Stage.WELCOME
        if not resumed:
            self._session.accept_consent()
        return resumed

    def current_design(self) -> Design:
        return self.session.current_design

    async def finish_tutorial(self) -> None:
        self.session.finish_tutorial()

    async def show_design(self, design: Design, version: int | None) -> None:
        if version is None:
            self.session.set_design(design)
        else:
            self.session.load_earlier_design(version)

    async def set_alleles(self, assignments: tuple[tuple[str, Any], ...]) -> None:
        design = self.session.current_design
        for path, value in assignments:
            design = set_allele(design, path, value)
        self.session.set_design(design)

    async def load(self, version: int) -> None:
        self.session.load_earlier_design(version)

    async def simulate(self) -> SimulationRecord:
        session = self.session
        design, env = session.current_design, session.current_environment
        assert env is not None
        started_at = utc_now_iso()
        summary = self.simulate_fn(design, env, self.config.simulation_duration_s)
        return session.record_simulation(design, summary, started_at, utc_now_iso())

    async def move_on(self) -> None:
        if self.session.stage is Stage.PRACTICE:
            self.session.finish_practice()
        else:
            self.session.next_environment()

    async def finish(self) -> None:
        pass

    def close(self) -> None:
        if self._session is not None:
            self._session.close()


def replay_config(script: ReplayScript, config: StudyConfig) -> StudyConfig:
    """The config a replay runs under: no wait between simulations; ReplayScriptError if the script does not fit."""
    config = dataclasses.replace(config, min_seconds_between_simulations=0.0)
    check_script_fits(script, config)
    return config


def simulate_summary(design: Design, environment: str, duration_s: float) -> ResultSummary:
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
    """``drive_replay`` with ``SessionActions``: the whole protocol from a script with NO UI.

    Runs with ``min_seconds_between_simulations = 0``. Callable with or without a running event loop
    (the session actions never wait on anything, so the driver runs to completion in one step).
    """
    config = replay_config(script, config)
    actions = SessionActions(script, config, simulate_fn or simulate_summary)
    try:
        return _run_without_loop(drive_replay(script, config, actions, on_record=on_record))
    finally:
        actions.close()


def _run_without_loop(coroutine: Coroutine[Any, Any, ReplayReport]) -> ReplayReport:
    try:
        coroutine.send(None)
    except StopIteration as done:
        return done.value
    coroutine.close()
    raise RuntimeError("the headless replay waited on something; SessionActions must not await")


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
