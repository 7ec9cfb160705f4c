"""The one replay driver: ``drive_replay`` walks a script's stages through a ``ReplayActions`` and reports.

``ReplayActions`` is how it acts: ``study.replay.headless.SessionActions``
calls the session directly, ``tui/replay.py`` presses the app's controls.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from evorobogami.sim.design import Design, neutral_design
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import StudyError
from evorobogami.study.protocol import SimulationRecord, Stage, StudySession
from evorobogami.study.replay.script import ReplayScript, ReplayStep, SetStep, SimulateStep, apply_step_to_design


@dataclass
class ReplayReport:
    participant: str
    resumed: bool
    simulations: int = 0
    fitness: dict[str, list[float | None]] = field(default_factory=dict)
    mismatches: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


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
        if isinstance(step, SimulateStep):
            record = await actions.simulate()
            if record.design != design:
                raise StudyError(f"replay {script.participant}: {env} v{record.version} simulated another design "
                                 "than the script's")
            report.simulations += 1
            if on_record is not None:
                on_record(record)
            continue
        design = apply_step_to_design(step, design, [r.design for r in session.history(env)])
        if isinstance(step, SetStep):
            await actions.set_alleles(step.assignments)
        else:
            await actions.load(step.version)
        if actions.current_design() != design:
            raise StudyError(f"replay {script.participant}: {env} step {number} left another design than the "
                             "script's")
    report.fitness[env] = [record.fitness for record in session.history(env)]


def steps_after_simulations(steps: tuple[ReplayStep, ...], done: int) -> tuple[ReplayStep, ...]:
    """The steps still to run when ``done`` of the phase's simulations are already in the log.

    Resuming skips everything up to and including the ``done``-th simulate step:
    the design those steps built is the last saved one.
    """
    if done == 0:
        return steps
    simulated = 0
    for index, step in enumerate(steps):
        if isinstance(step, SimulateStep):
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
