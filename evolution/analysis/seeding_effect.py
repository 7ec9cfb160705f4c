"""What the human seeds did to the search: each seeded condition against H0, beside the paper's effect.

The paper's first research question: what do human designs in the initial
population do to the search? Its answer is a delay in coverage that grows with
the number of human seeds and with the terrain's difficulty. For every
condition with human seeds and every coverage milestone (30-90% of the map),
this module compares the iterations at which its runs reached the milestone
with H0's: the mean difference with its 95% bootstrap interval, Cliff's delta
and a two-sided Mann-Whitney U test (``analysis.stats.compare``) over the runs
that reached it, and the direction
in words beside the direction of the paper's means ("H30 reaches 50% later
than H0 in the Sine, as in the paper"). A milestone that some runs did not
reach within the run's length is reported with how many did, never filled in.

It also describes the seeds themselves, from the run folders only
(``seeds.json`` and ``lineage.csv``): how many, how many synthetic, from how
many participants, how many distinct genomes and feature-map cells, and their
fitness as the run measured it in its initial evaluation, beside the random
designs of the H0 runs of the same environment. These are the properties of
the seeds that can make an effect differ from the paper's, where the seeds
were 13 people's designs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evorobogami.evolution.analysis.lineage_report import read_lineage
from evorobogami.evolution.analysis.measures import MILESTONE_LEVELS, coverage_milestones
from evorobogami.evolution.analysis.paper import PaperFigures
from evorobogami.evolution.analysis.runs import RunRecord
from evorobogami.evolution.analysis.stats import Comparison, compare, direction
from evorobogami.evolution.analysis.tables import interval_text, markdown_table, number_cell, p_value_text, write_csv
from evorobogami.evolution.run_folder import RunFolder

BASELINE = "H0"
MIN_RUNS_FOR_A_TEST = 2
_WORDS = {"+": "later than", "-": "earlier than", "~": "at about the same iteration as"}


@dataclass(frozen=True)
class MilestoneEffect:
    """One seeded condition against H0 at one coverage milestone (iterations; NaN where not reached)."""

    env: str
    condition: str
    level: float
    baseline_mean: float
    condition_mean: float
    baseline_reached: int
    baseline_runs: int
    condition_reached: int
    condition_runs: int
    difference: float  # condition mean minus baseline mean, over the runs that reached the milestone
    symbol: str  # "+" later, "-" earlier, "~" about the same, "n/a"
    p_value: float  # two-sided Mann-Whitney U over the runs that reached it; NaN when a side has fewer than 2
    significant: bool
    paper_baseline: float | None
    paper_condition: float | None
    paper_symbol: str | None
    agrees_with_paper: bool | None  # None: the paper has no such figure, or the direction is n/a
    cliffs_delta: float = math.nan  # of the condition's iterations against H0's (+1: every run later)
    ci_low: float = math.nan  # 95% bootstrap interval of ``difference``
    ci_high: float = math.nan

    @property
    def level_text(self) -> str:
        return f"{round(self.level * 100)}%"

    def sentence(self) -> str:
        """The effect in words, e.g. "H30 reaches 50% later than H0 in the Sine, as in the paper"."""
        where = f"in the {self.env.title()}"
        if self.symbol == "n/a":
            text = (f"{self.condition} ({self.condition_reached}/{self.condition_runs} runs) and {BASELINE} "
                    f"({self.baseline_reached}/{self.baseline_runs}) cannot be compared at {self.level_text} {where}")
        else:
            text = f"{self.condition} reaches {self.level_text} {_WORDS[self.symbol]} {BASELINE} {where}"
            tested = f"p = {p_value_text(self.p_value)}" if math.isfinite(self.p_value) else "too few runs for a test"
            text += f" ({self.difference:+.1f} iterations, {tested})"
            if math.isfinite(self.ci_low):
                text += (f" with a 95% bootstrap interval of [{self.ci_low:+.1f}, {self.ci_high:+.1f}] and Cliff's "
                         f"delta {self.cliffs_delta:+.2f}")
        unreached = []
        for name, reached, runs in ((self.condition, self.condition_reached, self.condition_runs),
                                    (BASELINE, self.baseline_reached, self.baseline_runs)):
            if reached < runs:
                unreached.append(f"{runs - reached} of {runs} {name} runs did not reach it")
        if unreached:
            text += " [" + "; ".join(unreached) + "]"
        if self.agrees_with_paper is not None:
            text += ", as in the paper" if self.agrees_with_paper else ", unlike the paper"
            text += f" ({BASELINE} {self.paper_baseline:.1f}, {self.condition} {self.paper_condition:.1f})"
        return text

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "level": self.level_text, "sentence": self.sentence()}


@dataclass(frozen=True)
class EarlyFitness:
    """The archive's mean and best fitness (m) at one early iteration, mean and std over one condition's runs."""

    env: str
    condition: str
    iteration: int
    runs: int
    coverage: float  # fraction of the map, mean over runs
    mean_fitness: float
    mean_fitness_std: float
    best_fitness: float
    best_fitness_std: float
    p_mean_vs_baseline: float  # Mann-Whitney U of the runs' mean fitness against H0's; NaN for H0 itself
    p_best_vs_baseline: float
    delta_mean_vs_baseline: float = math.nan  # Cliff's delta against H0's runs
    delta_best_vs_baseline: float = math.nan
    ci_mean_low: float = math.nan  # 95% bootstrap interval of the mean fitness minus H0's
    ci_mean_high: float = math.nan
    ci_best_low: float = math.nan  # ... and of the best fitness minus H0's
    ci_best_high: float = math.nan


@dataclass(frozen=True)
class SeedProfile:
    """One condition's human seeds over its runs, as the runs measured them (fitness in m)."""

    env: str
    condition: str
    runs: int
    seeds: int  # human designs per run
    synthetic_seeds: int  # of the distinct genomes
    participants: int
    distinct_genomes: int  # over all runs of the condition (a design a participant saved twice counts once)
    cells: int  # distinct feature-map cells the seeds landed in
    seed_mean_fitness: float  # measured in the runs' initial evaluation
    seed_best_fitness: float
    random_designs: int  # H0's random initial designs in this environment
    random_cells: int
    random_mean_fitness: float
    random_best_fitness: float
    seeds_better_than_random_best: int  # seeds fitter than the best random design


def tested_comparison(comparison: Comparison) -> Comparison:
    """No p-value from one run against one (a rank test of two numbers always gives p = 1: it says nothing)."""
    if min(comparison.row_n, comparison.column_n) >= MIN_RUNS_FOR_A_TEST:
        return comparison
    return dataclasses.replace(comparison, p_value=math.nan, significant=False)


def milestone_effects(
    env: str, groups: Mapping[str, Sequence[RunRecord]], paper: PaperFigures,
    levels: Sequence[float] = MILESTONE_LEVELS,
) -> list[MilestoneEffect]:
    """Every seeded condition against H0 at every level (empty without H0 or without a seeded condition)."""
    if BASELINE not in groups:
        return []
    reached = {c: [coverage_milestones(r, levels) for r in records] for c, records in groups.items()}
    effects = []
    for condition in groups:
        if condition == BASELINE:
            continue
        for level in levels:
            iterations = {name: [m[level] for m in reached[name]] for name in (BASELINE, condition)}
            comparison = tested_comparison(compare(iterations, [BASELINE, condition])[0])
            paper_baseline = paper.milestone("coverage", env, BASELINE, level)
            paper_condition = paper.milestone("coverage", env, condition, level)
            paper_symbol = agrees = None
            if paper_baseline is not None and paper_condition is not None:
                paper_symbol = direction(paper_baseline, paper_condition)
                if comparison.symbol != "n/a":
                    agrees = paper_symbol == comparison.symbol
            effects.append(MilestoneEffect(
                env=env, condition=condition, level=level,
                baseline_mean=comparison.row_mean, condition_mean=comparison.column_mean,
                baseline_reached=comparison.row_n, baseline_runs=len(groups[BASELINE]),
                condition_reached=comparison.column_n, condition_runs=len(groups[condition]),
                difference=comparison.difference, symbol=comparison.symbol, p_value=comparison.p_value,
                significant=comparison.significant, paper_baseline=paper_baseline,
                paper_condition=paper_condition, paper_symbol=paper_symbol, agrees_with_paper=agrees,
                cliffs_delta=comparison.cliffs_delta, ci_low=comparison.ci_low, ci_high=comparison.ci_high,
            ))
    return effects


def early_iterations(iterations: int) -> tuple[int, ...]:
    """The initial population (0) and a quarter of the run: the "early" fitness a seeded start should lift."""
    quarter = max(1, round(iterations / 4))
    return (0, quarter) if quarter <= iterations else (0,)


def early_fitness(env: str, groups: Mapping[str, Sequence[RunRecord]]) -> list[EarlyFitness]:
    """Mean and best fitness at ``early_iterations`` of the shortest run, per condition."""
    shortest = min(len(r.metrics["iteration"]) for records in groups.values() for r in records) - 1
    rows = []
    for iteration in early_iterations(shortest):
        values = {column: {c: [float(r.metrics[column][iteration]) for r in records] for c, records in groups.items()}
                  for column in ("mean_fitness", "best_fitness")}
        for condition, records in groups.items():
            tests: list[Comparison | None] = []
            for column in ("mean_fitness", "best_fitness"):
                if condition == BASELINE or BASELINE not in groups:
                    tests.append(None)
                else:
                    tests.append(tested_comparison(compare(values[column], [BASELINE, condition])[0]))
            p_values = [t.p_value if t else math.nan for t in tests]
            deltas = [t.cliffs_delta if t else math.nan for t in tests]
            intervals = [(t.ci_low, t.ci_high) if t else (math.nan, math.nan) for t in tests]
            mean, best = values["mean_fitness"][condition], values["best_fitness"][condition]
            rows.append(EarlyFitness(
                env=env, condition=condition, iteration=iteration, runs=len(records),
                coverage=float(np.mean([r.metrics["coverage"][iteration] for r in records])),
                mean_fitness=float(np.mean(mean)), mean_fitness_std=float(np.std(mean)),
                best_fitness=float(np.mean(best)), best_fitness_std=float(np.std(best)),
                p_mean_vs_baseline=p_values[0], p_best_vs_baseline=p_values[1],
                delta_mean_vs_baseline=deltas[0], delta_best_vs_baseline=deltas[1],
                ci_mean_low=intervals[0][0], ci_mean_high=intervals[0][1],
                ci_best_low=intervals[1][0], ci_best_high=intervals[1][1],
            ))
    return rows


@dataclass(frozen=True)
class _InitialDesign:
    origin: str
    participant: str
    synthetic: bool
    genome: tuple[float, ...]
    fitness: float
    cell: int


def _initial_designs(run: Path) -> list[_InitialDesign] | None:
    """A run's initial population with the fitness and cell it measured; None without ``lineage.csv``."""
    lineage = read_lineage(run)
    if lineage is None:
        return None
    population = RunFolder(run).read_seeds().population
    initial = [row for row in lineage if row.iteration == 0]  # ids 0..N-1 follow seeds.json's order
    return [
        _InitialDesign(origin=seed.origin.origin, participant=seed.origin.participant or "",
                       synthetic=bool(seed.origin.synthetic), genome=seed.genome,
                       fitness=row.fitness, cell=row.cell)
        for seed, row in zip(population, initial, strict=True)
    ]


def _finite(values: Sequence[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def seed_profiles(env: str, groups: Mapping[str, Sequence[RunRecord]]) -> list[SeedProfile]:
    """One profile per seeded condition whose runs have lineage; random designs from H0's runs."""
    initial = {c: [d for r in records for d in (_initial_designs(r.path) or [])] for c, records in groups.items()}
    randoms = [d for d in initial.get(BASELINE, []) if d.origin == "random"]
    random_fitness = _finite([d.fitness for d in randoms])
    random_best = max(random_fitness) if random_fitness else math.nan
    profiles = []
    for condition, records in groups.items():
        # The top-N choice is deterministic, so every repeat holds the same seeds: count each genome once.
        humans = list({d.genome: d for d in reversed(initial[condition]) if d.origin == "human"}.values())
        if not humans:
            continue
        fitness = _finite([d.fitness for d in humans])
        profiles.append(SeedProfile(
            env=env, condition=condition, runs=len(records), seeds=records[0].config.humans,
            synthetic_seeds=sum(d.synthetic for d in humans),
            participants=len({d.participant for d in humans}),
            distinct_genomes=len(humans),
            cells=len({d.cell for d in humans if d.cell >= 0}),
            seed_mean_fitness=float(np.mean(fitness)) if fitness else math.nan,
            seed_best_fitness=max(fitness) if fitness else math.nan,
            random_designs=len(randoms), random_cells=len({d.cell for d in randoms if d.cell >= 0}),
            random_mean_fitness=float(np.mean(random_fitness)) if random_fitness else math.nan,
            random_best_fitness=random_best,
            seeds_better_than_random_best=sum(f > random_best for f in fitness) if math.isfinite(random_best) else 0,
        ))
    return profiles


def smallest_p_value(first: int, second: int) -> float:
    """The smallest two-sided p a Mann-Whitney U test can give for samples of these sizes (no ties)."""
    return min(1.0, 2 / math.comb(first + second, first)) if first and second else math.nan



def _with_runs(value: float, reached: int, runs: int) -> str:
    """A mean over runs, always with how many runs it is of (a partial campaign must say so)."""
    text = number_cell(value, 1)
    return f"{text} (n={runs})" if reached == runs else f"{text} ({reached}/{runs} reached)"


def effect_table(effects: Sequence[MilestoneEffect], *, with_env: bool = False) -> str:
    """The effects as one Markdown table (``with_env``: a first column naming the environment)."""
    header = ["coverage", "condition", f"{BASELINE} (measured)", "condition (measured)", "difference",
              "95% bootstrap interval", "Cliff's delta", "p", f"paper {BASELINE} / condition", "direction"]
    rows = []
    for e in effects:
        paper = ("n/a" if e.paper_baseline is None or e.paper_condition is None
                 else f"{e.paper_baseline:.1f} / {e.paper_condition:.1f}")
        verdict = {"+": "later", "-": "earlier", "~": "about the same", "n/a": "n/a"}[e.symbol]
        if e.agrees_with_paper is not None:
            verdict += ", as in the paper" if e.agrees_with_paper else ", unlike the paper"
        difference = "n/a" if e.symbol == "n/a" else f"{e.difference:+.1f}"
        rows.append(([e.env] if with_env else []) + [
            e.level_text, e.condition, _with_runs(e.baseline_mean, e.baseline_reached, e.baseline_runs),
            _with_runs(e.condition_mean, e.condition_reached, e.condition_runs),
            f"**{difference}**" if e.significant else difference, interval_text(e.ci_low, e.ci_high, 1),
            number_cell(e.cliffs_delta, 2), p_value_text(e.p_value), paper, verdict,
        ])
    return markdown_table((["environment"] if with_env else []) + header, rows)


def _against_baseline(p_value: float, delta: float, interval: tuple[float, float]) -> str:
    """p, Cliff's delta and the interval of the difference from H0 in one cell ("-" for H0 itself)."""
    if not math.isfinite(delta):
        return "-"
    return f"{p_value_text(p_value)}; {delta:+.2f}; {interval_text(*interval, 3)}"


def _seed_statement(profile: SeedProfile, paper: PaperFigures) -> str:
    kind = ("SYNTHETIC participants (scripted designers, study/synthetic.py), not people"
            if profile.synthetic_seeds == profile.distinct_genomes
            else f"{profile.synthetic_seeds} of them synthetic" if profile.synthetic_seeds else "participants")
    human_mean = paper.table3_value(profile.env, "mean", "human")
    h0_initial = paper.table3_value(profile.env, "mean", "H0_initial")
    paper_text = ""
    if human_mean is not None and h0_initial is not None:
        paper_text = (f" In the paper the people's designs in this environment averaged {human_mean:.3f} m against "
                      f"{h0_initial:.3f} m for H0's initial archive (Table 3, in metres).")
    return (
        f"{profile.condition}: its {profile.seeds} seeds are {profile.distinct_genomes} distinct designs of "
        f"{profile.participants} {kind}, in {profile.cells} feature-map cells (H0's {profile.random_designs} random "
        f"initial designs: {profile.random_cells} cells). Measured in the runs, the seeds' fitness is "
        f"{number_cell(profile.seed_mean_fitness)} m on average (best {number_cell(profile.seed_best_fitness)} m), "
        f"the random designs' {number_cell(profile.random_mean_fitness)} m "
        f"(best {number_cell(profile.random_best_fitness)} m); "
        f"{profile.seeds_better_than_random_best} seeds beat the best random design.{paper_text}"
    )


def seeding_section(
    env: str, groups: Mapping[str, Sequence[RunRecord]], tables: Path, files: list[Path]
) -> tuple[list[str], list[MilestoneEffect]]:
    """The report's "Human seeds against H0" lines for one environment, and the effects they show."""
    from evorobogami.evolution.analysis.paper import load_paper

    if BASELINE not in groups or len(groups) < 2:
        return [], []
    paper = load_paper()
    effects = milestone_effects(env, groups, paper)
    early = early_fitness(env, groups)
    profiles = seed_profiles(env, groups)
    write_csv(tables / f"{env}-seeding-effect.csv", [e.to_dict() for e in effects], files)
    write_csv(tables / f"{env}-early-fitness.csv", early, files)
    if profiles:
        write_csv(tables / f"{env}-seeds.csv", profiles, files)
    sizes = sorted({(len(groups[BASELINE]), len(records)) for c, records in groups.items() if c != BASELINE})
    floors = "; ".join(f"with {a} against {b} runs the smallest exact p is {p_value_text(smallest_p_value(a, b))} "
                       "(where "
                       "values tie, scipy's normal approximation can print less, with no more evidence)"
                       if min(a, b) >= MIN_RUNS_FOR_A_TEST else f"{a} against {b} runs allow no test"
                       for a, b in sizes)
    lines = [
        f"### Human seeds against {BASELINE}", "",
        f"The paper's first research question: what do human designs in the initial population do to the search? "
        f"Each seeded condition against {BASELINE}: the mean iteration at which its runs first reached each "
        "coverage, over the runs that reached it (n: runs; k/n reached: only k of n did within the run's length), "
        "the difference "
        f"(condition minus {BASELINE}; later = a delay) with its 95% bootstrap interval (seeded; percentile, each "
        "side resampled on its own), Cliff's delta (+1: every run of the condition later than every "
        f"{BASELINE} run), a two-sided Mann-Whitney U test over the runs that reached "
        "it (**bold**: p < 0.05), and the paper's means (10 runs of 2000 iterations) with the direction of its "
        f"effect. Here {floors}: a direction is a tendency, not a finding, unless the test says otherwise.", "",
        effect_table(effects), "",
        *[f"- {e.sentence()}." for e in effects if e.level in (0.3, 0.5, 0.7)], "",
        "Early fitness: the archive's coverage and its mean and best fitness (m) after the initial population "
        f"(iteration 0) and a quarter of the way in; mean ± std over runs; against {BASELINE}: the Mann-Whitney U "
        f"p; Cliff's delta; the 95% bootstrap interval of the difference from {BASELINE}'s mean (m).", "",
        markdown_table(
            ["iteration", "condition", "runs", "coverage", "mean fitness (m)", f"vs {BASELINE}: p; delta; interval",
             "best fitness (m)", f"vs {BASELINE}: p; delta; interval"],
            [[str(r.iteration), r.condition, str(r.runs), f"{100 * r.coverage:.1f}%",
              f"{r.mean_fitness:.3f} ± {r.mean_fitness_std:.3f}",
              _against_baseline(r.p_mean_vs_baseline, r.delta_mean_vs_baseline, (r.ci_mean_low, r.ci_mean_high)),
              f"{r.best_fitness:.3f} ± {r.best_fitness_std:.3f}",
              _against_baseline(r.p_best_vs_baseline, r.delta_best_vs_baseline, (r.ci_best_low, r.ci_best_high))]
             for r in early]), "",
    ]
    if profiles:
        lines += ["**What the seeds are.** " + " ".join(_seed_statement(p, paper) for p in profiles), "",
                  "Why the effect may differ from the paper's: a seed takes the place of a random design, which "
                  "lands in a cell of its own more often than designs from a few similar starting robots do, and "
                  "MAP-Elites breeds only from the archive's elites, so seeds that crowd into fewer cells start the "
                  "archive smaller (the coverage at iteration 0 above) and seeds much fitter than random ones keep "
                  "their cells longer. The paper measures the delay but tests no cause; how fit and how spread the "
                  "seeds are, measured here for these synthetic ones, is what differs from its people's designs.", ""]
    return lines, effects
