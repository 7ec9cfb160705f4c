"""What the study report measures: how each update changed the design, the per-environment table, where the
human designs fall on the evolution archive, and the human designs against evolution (the paper's Table 3).

Each table's row is a frozen dataclass whose ``to_dict`` is its CSV row (the
columns and their order are the report's file format).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from evorobogami.evolution.analysis.study_data import HumanSimulation, StudyData
from evorobogami.sim.design import Design, allele_paths, design_from_dict, get_allele

if TYPE_CHECKING:
    from evorobogami.evolution.analysis.runs import RunSet


@dataclass(frozen=True, kw_only=True)
class DesignChange:
    """One update (version ``update - 1`` -> ``update``) of one participant in one environment."""

    participant: str
    synthetic: bool
    env: str
    update: int
    alleles_changed: int
    genome_l1: float
    design_seconds: float  # from the end of the simulation before to the start of this one


@dataclass(frozen=True, kw_only=True)
class EnvironmentRow:
    """One environment: fitness (m) over the unique designs, NaN where there is none."""

    env: str
    participants: int
    synthetic_participants: int
    simulations: int
    unique_designs: int
    failed_simulations: int
    mean_fitness: float
    best_fitness: float
    mean_environment_seconds: float
    mean_seconds_per_update: float


@dataclass(frozen=True, kw_only=True)
class ChangeSummary:
    """One update index of one environment, over the participants who made it."""

    env: str
    update: int
    participants: int
    mean_alleles_changed: float
    median_alleles_changed: float
    mean_genome_l1: float
    median_genome_l1: float


@dataclass(frozen=True, kw_only=True)
class HumanVsEvolution:
    """One row of the paper's Table 3: the humans' mean (or best) fitness and each condition's archive's, after
    the initial population (``initial``) and at the end (``final``), mean over its ``runs`` repeats."""

    env: str
    row: Literal["mean", "best"]
    human: float
    initial: Mapping[str, float]  # condition -> fitness (m)
    final: Mapping[str, float]
    runs: Mapping[str, int]
    human_over_final_h0: float  # NaN where H0's final value is missing or not positive
    run_duration_s: str  # the runs' simulated seconds per evaluation, e.g. "30" or "4, 30"

    def to_dict(self) -> dict[str, Any]:
        """The CSV row: ``CONDITION_initial``, ``CONDITION_final`` and ``CONDITION_runs`` for each condition."""
        data: dict[str, Any] = {"env": self.env, "row": self.row, "human": self.human}
        for condition in self.initial:
            data[f"{condition}_initial"] = self.initial[condition]
            data[f"{condition}_final"] = self.final[condition]
            data[f"{condition}_runs"] = self.runs[condition]
        return {**data, "human_over_final_h0": self.human_over_final_h0, "run_duration_s": self.run_duration_s}


def alleles_changed(before: Design, after: Design) -> int:
    """Allele paths of either design whose values differ (a leg or link that only one has counts as changed)."""
    paths_before, paths_after = set(allele_paths(before)), set(allele_paths(after))
    changed = len(paths_before ^ paths_after)
    for path in paths_before & paths_after:
        changed += get_allele(before, path) != get_allele(after, path)
    return changed


def genome_l1(before: np.ndarray, after: np.ndarray) -> float:
    """L1 distance of two genomes (53 genes in [0, 1])."""
    return float(np.abs(np.asarray(after, dtype=float) - np.asarray(before, dtype=float)).sum())


def progressions(study: StudyData, env: str) -> dict[str, list[float | None]]:
    """participant -> fitness by version 0, 1, ... in one environment."""
    series: dict[str, list[float | None]] = {}
    for sim in sorted(study.of(env), key=lambda s: (s.participant, s.version)):
        series.setdefault(sim.participant, []).append(sim.fitness)
    return series


def design_changes(study: StudyData) -> list[DesignChange]:
    """One row per update (version k-1 -> k) per participant and environment."""
    rows = []
    by_key: dict[tuple[str, str], list[HumanSimulation]] = {}
    for sim in study.simulations:
        by_key.setdefault((sim.participant, sim.env), []).append(sim)
    for (participant, env), sims in sorted(by_key.items()):
        sims.sort(key=lambda s: s.version)
        for before, after in itertools.pairwise(sims):
            rows.append(DesignChange(
                participant=participant, synthetic=study.synthetic[participant], env=env,
                update=after.version, alleles_changed=alleles_changed(before.design, after.design),
                genome_l1=genome_l1(before.genome, after.genome),
                design_seconds=after.started_s - before.finished_s,
            ))
    return rows


def environment_table(study: StudyData, changes: list[DesignChange]) -> list[EnvironmentRow]:
    """One row per environment: its participants, simulations, unique designs, fitness and times."""
    rows = []
    for env in study.environments:
        sims = study.of(env)
        unique = study.unique.get(env, [])
        fitness = [r["fitness"] for r in unique if r["fitness"] is not None]
        seconds = [v for (_p, e), v in study.environment_seconds.items() if e == env and math.isfinite(v)]
        updates = [r.design_seconds for r in changes if r.env == env and math.isfinite(r.design_seconds)]
        participants = {s.participant for s in sims}
        rows.append(EnvironmentRow(
            env=env, participants=len(participants),
            synthetic_participants=sum(study.synthetic[p] for p in participants),
            simulations=len(sims), unique_designs=len(unique),
            failed_simulations=sum(s.fitness is None for s in sims),
            mean_fitness=float(np.mean(fitness)) if fitness else math.nan,
            best_fitness=max(fitness) if fitness else math.nan,
            mean_environment_seconds=float(np.mean(seconds)) if seconds else math.nan,
            mean_seconds_per_update=float(np.mean(updates)) if updates else math.nan,
        ))
    return rows


def change_summary(changes: list[DesignChange], environments: list[str]) -> list[ChangeSummary]:
    """Per environment and update index, the mean and median change over participants."""
    rows = []
    for env in environments:
        for update in sorted({r.update for r in changes if r.env == env}):
            picked = [r for r in changes if r.env == env and r.update == update]
            rows.append(ChangeSummary(
                env=env, update=update, participants=len(picked),
                mean_alleles_changed=float(np.mean([r.alleles_changed for r in picked])),
                median_alleles_changed=float(np.median([r.alleles_changed for r in picked])),
                mean_genome_l1=float(np.mean([r.genome_l1 for r in picked])),
                median_genome_l1=float(np.median([r.genome_l1 for r in picked])),
            ))
    return rows


def design_cells(designs: list[Design]) -> list[tuple[int, int]]:
    """The archive cell of each design: the evolution archive's own features and 20x20 grid."""
    from evorobogami.evolution.archive import cell_of, make_archive
    from evorobogami.sim.morphology import features

    if not designs:
        return []
    indices = make_archive().index_of(np.array([features(design) for design in designs]))
    return [cell_of(int(index)) for index in indices]


def human_cells(study: StudyData, env: str, *, unique_only: bool) -> list[tuple[tuple[int, int], float | None]]:
    """(archive cell, fitness) of each design, on the evolution archive's features and 20x20 grid."""
    if unique_only:
        designs = [(design_from_dict(r["design"]), r["fitness"]) for r in study.unique.get(env, [])]
    else:
        designs = [(s.design, s.fitness) for s in study.of(env)]
    cells = design_cells([design for design, _fitness in designs])
    return [(cell, fitness) for cell, (_design, fitness) in zip(cells, designs, strict=True)]


def human_vs_evolution(study: StudyData, runset: RunSet) -> tuple[list[HumanVsEvolution], list[str], list[str]]:
    """The paper's Table 3 rows (one mean row and one best row per environment), the conditions, and notes."""
    runs_dir = runset.runs_dir
    rows, notes = [], []
    conditions: list[str] = []
    for env in study.environments:
        groups = runset.by_condition(env)
        if not groups:
            notes.append(f"{env}: no finished runs in {runs_dir}")
            continue
        conditions += [c for c in groups if c not in conditions]
        fitness = [r["fitness"] for r in study.unique.get(env, []) if r["fitness"] is not None]
        durations = sorted({r.config.duration_s for records in groups.values() for r in records})
        kinds: tuple[tuple[Literal["mean", "best"], str, float], ...] = (
            ("mean", "mean_fitness", float(np.mean(fitness)) if fitness else math.nan),
            ("best", "best_fitness", max(fitness) if fitness else math.nan),
        )
        for kind, column, human in kinds:
            initial = {c: float(np.mean([r.metrics[column][0] for r in records])) for c, records in groups.items()}
            final = {c: float(np.mean([r.metrics[column][-1] for r in records])) for c, records in groups.items()}
            final_h0 = final.get("H0", math.nan)
            # A ratio to a final mean at or below zero says nothing (the paper's are all positive).
            rows.append(HumanVsEvolution(
                env=env, row=kind, human=human, initial=initial, final=final,
                runs={c: len(records) for c, records in groups.items()},
                human_over_final_h0=human / final_h0 if math.isfinite(final_h0) and final_h0 > 0 else math.nan,
                run_duration_s=", ".join(f"{d:g}" for d in durations),
            ))
    return rows, conditions, notes
