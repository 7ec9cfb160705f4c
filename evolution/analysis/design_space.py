"""Where humans and evolution go: the feature-map cells of the participants' designs against the final archives'.

The paper's open question: "are there regions that humans can reach that
evolution struggles with, or vice versa?" Per environment, on the runs' own
20 x 20 grid and features (``sim.morphology.features`` placed by the archive
of ``evolution.archive``: ``study_measures.design_cells``):

- human cells: the cells of the participants' designs that have a fitness (a
  failed simulation is not a robot an archive could hold: evolution discards
  failed evaluations too), with the best fitness per cell. The designs come
  from a study's data folder (every task simulation in the capture logs) or
  from a design dataset such as the one a campaign was seeded from
  (``evolution.seeding.load_designs``: an export, or the original study's
  files); a dataset holds each participant's design once, which changes no
  cell and no best fitness;
- evolution cells, per condition: the cells its final archives fill, the union
  over its repeats, with the best fitness per cell over them;
- each cell is "only humans", "only evolution" or "both"; in the shared cells
  the humans' best fitness against evolution's.

Cells come from the designs' shapes alone (the features do not depend on the
simulation), so they compare across any simulated duration; the fitness in a
shared cell compares only when the study and the runs simulated the same time
(the section says both).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from evorobogami.evolution.analysis import plots
from evorobogami.evolution.analysis.runs import RunRecord, RunSet
from evorobogami.evolution.analysis.study_data import StudyData, load_study
from evorobogami.evolution.analysis.study_measures import design_cells
from evorobogami.evolution.analysis.tables import markdown_table, number_cell, write_csv
from evorobogami.evolution.errors import AnalysisError, EvolutionError
from evorobogami.sim.design import Design, design_from_genome

Cell = tuple[int, int]
FIGURE_FILE = "design-space.png"
KINDS = ("only humans", "only evolution", "both")


@dataclass(frozen=True)
class HumanDesign:
    """One participant design with a fitness (m)."""

    env: str
    participant: str
    synthetic: bool
    design: Design
    fitness: float


@dataclass(frozen=True)
class HumanDesigns:
    """The participants' designs with a fitness, where they came from, and the time they were simulated for."""

    source: str
    designs: tuple[HumanDesign, ...]
    durations_s: tuple[float, ...]  # empty where the source does not record it (a dataset)

    @property
    def environments(self) -> list[str]:
        return list(dict.fromkeys(d.env for d in self.designs))

    @property
    def participants(self) -> dict[str, bool]:
        """participant -> synthetic."""
        return {d.participant: d.synthetic for d in self.designs}

    def of(self, env: str) -> list[HumanDesign]:
        return [d for d in self.designs if d.env == env]


def from_study(study: StudyData) -> HumanDesigns:
    """Every task simulation with a fitness in a study's capture logs."""
    designs = tuple(HumanDesign(env=s.env, participant=s.participant, synthetic=s.synthetic, design=s.design,
                                fitness=s.fitness)
                    for s in study.simulations if s.fitness is not None)
    return HumanDesigns(source=f"study data folder `{study.data_dir}`", designs=designs,
                        durations_s=tuple(sorted(study.durations_s)))


def from_dataset(path: Path) -> HumanDesigns:
    """Every design with a finite fitness in a design dataset (the seeding's reader, so any format it reads)."""
    from evorobogami.evolution.seeding import load_designs

    try:
        loaded = load_designs(path)
    except EvolutionError as exc:
        raise AnalysisError(str(exc)) from exc
    designs = tuple(HumanDesign(env=d.env, participant=d.participant, synthetic=d.synthetic,
                                design=design_from_genome(d.genome), fitness=d.fitness)
                    for d in loaded if math.isfinite(d.fitness))
    return HumanDesigns(source=f"design dataset `{path}`", designs=designs, durations_s=())


def load_human_designs(path: str | Path) -> HumanDesigns:
    """A study's data folder (it has ``participants/``) or a design dataset (a file, or a folder of them)."""
    from evorobogami.study.registry import participants_dir

    path = Path(path)
    if not path.exists():
        raise AnalysisError(f"{path} does not exist (expected a study data folder or a design dataset)")
    if participants_dir(path).is_dir():
        return from_study(load_study(path))
    return from_dataset(path)


@dataclass(frozen=True)
class RegionCounts:
    """One environment and condition: how many cells each side reached, and the fitness in the shared ones."""

    env: str
    condition: str
    runs: int
    human_cells: int
    evolution_cells: int
    only_humans: int
    only_evolution: int
    both: int
    humans_better: int  # shared cells where the humans' best beats evolution's best
    human_mean_best_shared: float  # mean over the shared cells of the humans' best fitness (m); NaN: none shared
    evolution_mean_best_shared: float


Region = Literal["only humans", "only evolution", "both"]
"""Who reached a cell: the participants' designs only, the final archives only, or both."""


@dataclass(frozen=True)
class CellRow:
    """One cell that humans or evolution reached, and what each side's best there was (NaN: not reached)."""

    env: str
    condition: str
    i: int
    j: int
    kind: Region
    human_best: float
    evolution_best: float


@dataclass(frozen=True)
class EnvironmentSpace:
    """One environment's human cells (best fitness each) and each condition's final-archive cells."""

    env: str
    human: Mapping[Cell, float]
    evolution: Mapping[str, Mapping[Cell, float]]  # condition -> cell -> best fitness over its repeats
    runs: Mapping[str, int]

    def kind(self, condition: str, cell: Cell) -> Region | None:
        ours, theirs = cell in self.human, cell in self.evolution[condition]
        return "both" if ours and theirs else "only humans" if ours else "only evolution" if theirs else None

    def counts(self, condition: str) -> RegionCounts:
        evolved = self.evolution[condition]
        shared = sorted(set(self.human) & set(evolved))
        return RegionCounts(
            env=self.env, condition=condition, runs=self.runs[condition], human_cells=len(self.human),
            evolution_cells=len(evolved), only_humans=len(set(self.human) - set(evolved)),
            only_evolution=len(set(evolved) - set(self.human)), both=len(shared),
            humans_better=sum(self.human[c] > evolved[c] for c in shared),
            human_mean_best_shared=float(np.mean([self.human[c] for c in shared])) if shared else math.nan,
            evolution_mean_best_shared=float(np.mean([evolved[c] for c in shared])) if shared else math.nan,
        )

    def cells(self, condition: str) -> list[CellRow]:
        evolved = self.evolution[condition]
        rows = []
        for cell in sorted(set(self.human) | set(evolved)):
            kind = self.kind(condition, cell)
            assert kind is not None
            rows.append(CellRow(env=self.env, condition=condition, i=cell[0], j=cell[1], kind=kind,
                                human_best=self.human.get(cell, math.nan),
                                evolution_best=evolved.get(cell, math.nan)))
        return rows


def _best(pairs: Sequence[tuple[Cell, float]]) -> dict[Cell, float]:
    best: dict[Cell, float] = {}
    for cell, fitness in pairs:
        if cell not in best or fitness > best[cell]:
            best[cell] = fitness
    return best


def archive_cells(records: Sequence[RunRecord]) -> dict[Cell, float]:
    """The cells the final archives fill (union over runs), with the best fitness per cell over them."""
    return _best([(e.cell, e.fitness) for record in records for e in record.archive.elites])


def environment_space(humans: HumanDesigns, groups: Mapping[str, Sequence[RunRecord]], env: str) -> EnvironmentSpace:
    designs = humans.of(env)
    human = _best(list(zip(design_cells([d.design for d in designs]), [d.fitness for d in designs], strict=True)))
    return EnvironmentSpace(env=env, human=human,
                            evolution={c: archive_cells(records) for c, records in groups.items()},
                            runs={c: len(records) for c, records in groups.items()})


def design_spaces(humans: HumanDesigns, runset: RunSet) -> tuple[list[EnvironmentSpace], list[str]]:
    """One space per environment that both the humans and the runs have, and the humans' environments without runs."""
    spaces, missing = [], []
    order = [env for env in runset.environments if env in humans.environments]
    for env in order + [env for env in humans.environments if env not in order]:
        groups = runset.by_condition(env)
        if groups:
            spaces.append(environment_space(humans, groups, env))
        else:
            missing.append(env)
    return spaces, missing



def design_space_section(
    humans: HumanDesigns, runset: RunSet, out: Path, files: list[Path], notes: list[str], *, heading: str = "##"
) -> list[str]:
    """The "Where humans and evolution go" lines; writes its CSVs under ``out/tables`` and its figure."""
    spaces, missing = design_spaces(humans, runset)
    if not spaces:
        notes.append(f"no environment of the {humans.source} has finished runs in {runset.runs_dir}: no 'Where "
                     "humans and evolution go'")
        return []
    counts = [space.counts(c) for space in spaces for c in space.evolution]
    write_csv(out / "tables" / "design-space.csv", counts, files)
    write_csv(out / "tables" / "design-space-cells.csv",
              [row for space in spaces for c in space.evolution for row in space.cells(c)], files)
    path = out / "figures" / FIGURE_FILE
    plots.plot_regions({space.env: {c: {cell: kind for cell in set(space.human) | set(space.evolution[c])
                                        if (kind := space.kind(c, cell)) is not None} for c in space.evolution}
                        for space in spaces}, path)
    files.append(path)
    durations = sorted({r.config.duration_s for r in runset.records})
    study_durations = list(humans.durations_s)
    same_time = study_durations == durations
    participants = humans.participants
    synthetic = sum(participants.values())
    who = (f"{len(participants)} participants" + (
        " (all SYNTHETIC, scripted, not people)" if synthetic == len(participants)
        else f" ({synthetic} of them SYNTHETIC, scripted, not people)" if synthetic else ""))
    table = markdown_table(
        ["env", "condition", "runs", "human cells", "evolution cells", "only humans", "only evolution", "both",
         "shared: humans better", "shared: human best (m)", "shared: evolution best (m)"],
        [[c.env, c.condition, str(c.runs), str(c.human_cells), str(c.evolution_cells), str(c.only_humans),
          str(c.only_evolution), str(c.both), f"{c.humans_better}/{c.both}", number_cell(c.human_mean_best_shared),
          number_cell(c.evolution_mean_best_shared)] for c in counts])
    return [
        f"{heading} Where humans and evolution go", "",
        "The paper's open question: are there regions that humans can reach that evolution struggles with, or "
        f"vice versa? The designs of {who} with a fitness (from the {humans.source}; a failed simulation is left "
        "out, as evolution discards failed evaluations), placed on the runs' 20x20 feature map (body length x "
        "leg-length std, the archive's own features and grid), against the cells the final archives of each "
        f"condition fill (the union over its runs, from `{runset.runs_dir}`).", "",
        table, "",
        *([f"The study's environments without finished runs, left out: {', '.join(missing)}.", ""] if missing else []),
        "Shared cells: those both reached; humans better: cells whose best human design is fitter than the best "
        "elite any of the condition's runs left there; the two means are over the shared cells. "
        + (f"The study and the runs both simulated {', '.join(f'{d:g}' for d in durations)} s."
           if same_time else
           f"The runs simulated {', '.join(f'{d:g}' for d in durations)} s and the humans' designs "
           + (f"{', '.join(f'{d:g}' for d in study_durations)} s" if study_durations else
              "an unrecorded time (a dataset does not record it)")
           + ": the cells compare whatever the time, the fitness only at the same time (it grows with the "
           "simulated time)."), "",
        f"![where humans and evolution go](figures/{FIGURE_FILE})", "",
        "*Each environment (row) and condition (column): cells only the participants' designs reached, cells only "
        "the final archives reached, and cells both reached.*", "",
    ]
