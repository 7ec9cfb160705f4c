"""The study's data for its report: every task simulation of a data folder's capture logs, and each
participant's time per environment (``load_study``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evorobogami.evolution.errors import AnalysisError
from evorobogami.fields import is_number
from evorobogami.sim.design import Design
from evorobogami.sim.environments import TASK_ENVIRONMENTS

if TYPE_CHECKING:
    from evorobogami.study.export import DatasetRecord



@dataclass(frozen=True)
class HumanSimulation:
    """One task simulation from a capture log; fitness in metres (None: failed); times in epoch seconds."""

    participant: str
    synthetic: bool
    env: str
    version: int
    fitness: float | None
    design: Design
    genome: np.ndarray = field(repr=False, compare=False)
    started_s: float = math.nan
    finished_s: float = math.nan


@dataclass
class StudyData:
    """Every task simulation of the included participants, with their time per environment."""

    data_dir: Path
    simulations: list[HumanSimulation]
    synthetic: dict[str, bool]  # participant -> synthetic
    environment_seconds: dict[tuple[str, str], float]  # (participant, env) -> start to end
    unique: dict[str, list[DatasetRecord]]  # env -> the export's unique-design records
    warnings: list[str] = field(default_factory=list)
    durations_s: set[float] = field(default_factory=set)  # the study's simulation_duration_s, from session_start
    excluded: list[str] = field(default_factory=list)
    unfinished: set[str] = field(default_factory=set)  # included participants with no session_end in their log

    @property
    def simulated_environments(self) -> list[str]:
        """The environments with at least one task simulation so far (a study in progress may have none)."""
        return [env for env in self.environments if any(s.env == env for s in self.simulations)]

    @property
    def environments(self) -> list[str]:
        names = {s.env for s in self.simulations} | set(self.unique)
        return sorted(names, key=lambda e: (TASK_ENVIRONMENTS.index(e) if e in TASK_ENVIRONMENTS else 99, e))

    def of(self, env: str) -> list[HumanSimulation]:
        return [s for s in self.simulations if s.env == env]

    def label(self, participant: str) -> str:
        return participant + ("*" if self.synthetic.get(participant) else "")


def _epoch(text: Any) -> float:
    from evorobogami.study.log import iso_to_epoch

    try:
        return iso_to_epoch(str(text))
    except (TypeError, ValueError):
        return math.nan


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def load_study(data_dir: str | Path, *, exclude_synthetic: bool = False) -> StudyData:
    """Read every participant's capture log (typed events; damaged lines are warnings, skipped)."""
    from evorobogami.study.errors import StudyError
    from evorobogami.study.events import (
        PRACTICE_ENVIRONMENT,
        EnvironmentEnd,
        EnvironmentStart,
        SessionEnd,
        SessionStart,
        SimulationRecord,
    )
    from evorobogami.study.export import collect_dataset
    from evorobogami.study.log import iter_log
    from evorobogami.study.registry import events_path, list_participants

    data_dir = Path(data_dir)
    try:
        dataset, warnings = collect_dataset(data_dir)
    except StudyError as exc:
        raise AnalysisError(str(exc)) from exc
    study = StudyData(data_dir=data_dir, simulations=[], synthetic={}, environment_seconds={}, unique={},
                      warnings=list(warnings))
    for participant in list_participants(data_dir):
        # Only the events the report uses are kept (a long log's design edits are read and dropped).
        used = SessionStart | EnvironmentStart | EnvironmentEnd | SessionEnd | SimulationRecord
        events = [event for _line, event in iter_log(events_path(data_dir, participant), root=data_dir, warnings=[])
                  if isinstance(event, used)]
        first = next((e for e in events if isinstance(e, SessionStart) and e.environment_order is not None), None)
        synthetic = bool(first is not None and first.synthetic)
        duration = (first.config or {}).get("simulation_duration_s") if first is not None else None
        if is_number(duration, finite=False):
            study.durations_s.add(float(duration))
        if synthetic and exclude_synthetic:
            study.excluded.append(participant)
            continue
        study.synthetic[participant] = synthetic
        if not any(isinstance(e, SessionEnd) for e in events):
            study.unfinished.add(participant)
        starts: dict[str, float] = {}
        for event in events:
            if isinstance(event, EnvironmentStart):
                starts[event.environment] = event.epoch
            elif isinstance(event, EnvironmentEnd) and event.environment in starts:
                study.environment_seconds[(participant, event.environment)] = event.epoch - starts[event.environment]
            elif isinstance(event, SimulationRecord) and event.environment != PRACTICE_ENVIRONMENT:
                study.simulations.append(HumanSimulation(
                    participant=participant, synthetic=synthetic, env=event.environment, version=event.version,
                    fitness=_finite(event.fitness), design=event.design, genome=np.array(event.genome),
                    started_s=_epoch(event.started_at), finished_s=event.finished_epoch,
                ))
    excluded = set(study.excluded)
    study.unique = {env: [r for r in records if r["participant"] not in excluded]
                    for env, records in dataset["environments"].items()}
    if not study.synthetic:
        raise AnalysisError(f"{data_dir}: every participant is synthetic and was excluded (--exclude-synthetic)")
    return study
