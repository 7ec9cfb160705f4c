"""The replay with no UI: ``SessionActions`` on a ``StudySession``, and ``run_replay_headless`` (tests, data
generation, benchmarks)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Coroutine
from typing import Any

from evorobogami.sim.design import Design, set_allele
from evorobogami.sim.summary import ResultSummary
from evorobogami.study.config import StudyConfig
from evorobogami.study.log import utc_now_iso
from evorobogami.study.protocol import SimulationRecord, Stage, StudySession
from evorobogami.study.replay.driver import ReplayReport, drive_replay
from evorobogami.study.replay.script import ReplayScript, check_script_fits

SimulateFn = Callable[[Design, str, float], ResultSummary]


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
    from evorobogami.sim.simulation import simulate

    return simulate(design, environment, duration_s=duration_s).summary()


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
        report: ReplayReport = done.value
        return report
    coroutine.close()
    raise RuntimeError("the headless replay waited on something; SessionActions must not await")
