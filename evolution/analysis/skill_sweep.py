"""How the seeding effect changes with the seeds' skill: seeded conditions of one size from cohorts of several skills.

A skill sweep is a set of conditions ``H<N>-<skill>`` (for example
``H30-novice``, ``H30-intermediate``, ``H30-expert``: the same number of
seeds, each from a synthetic cohort of one skill level, ``study/synthetic.py``)
beside ``H0`` in one environment; a plain ``H<N>`` of the same size (seeded
from another dataset, such as the hill climbers of ``synthetic-designs.json``)
joins it as one more point. For each seeded condition, against H0:

- the coverage delay: iterations to 30%, 50% and 70% coverage, condition minus
  H0, over the runs that reached it;
- the early mean fitness: the archive's mean fitness a quarter of the way in
  (``seeding_effect.early_iterations``), condition minus H0;
- the best fitness after N iterations (the shortest run's last iteration),
  condition minus H0;

each with its 95% bootstrap interval, Cliff's delta and the Mann-Whitney p
(``analysis.stats.compare``), against the seeds' own mean fitness as the runs
measured it (``seeding_effect.seed_profiles``): the skill on a scale the
search feels. A figure draws the three differences against the seeds' fitness.
The section appears when an environment has H0 and two or more such
conditions.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evorobogami.evolution.analysis.measures import coverage_milestones
from evorobogami.evolution.analysis.runs import RunRecord
from evorobogami.evolution.analysis.seeding_effect import BASELINE, early_iterations, seed_profiles, tested_comparison
from evorobogami.evolution.analysis.stats import compare
from evorobogami.evolution.analysis.tables import (
    interval_text,
    markdown_table,
    number_cell,
    p_value_text,
    pyplot,
    save_figure,
    write_csv,
)

SKILL_ORDER = ("novice", "intermediate", "expert")  # study/synthetic.py's SKILLS, weakest first
SWEEP_LEVELS = (0.3, 0.5, 0.7)
_SKILLED = re.compile(r"(H\d+)-([A-Za-z0-9_]+)")


@dataclass(frozen=True)
class SkillPoint:
    """One seeded condition of a sweep against H0 (iterations for coverage, metres for fitness)."""

    env: str
    condition: str
    skill: str  # the cohort's level, or "other" for a plain H<N>
    runs: int
    baseline_runs: int
    seed_mean_fitness: float  # the seeds' mean fitness as the runs measured it (NaN without lineage)
    seed_best_fitness: float
    measure: str  # "coverage 50%", "mean fitness at 8", "best fitness at 30"
    baseline_mean: float
    condition_mean: float
    difference: float  # condition minus H0
    ci_low: float
    ci_high: float
    cliffs_delta: float
    p_value: float
    condition_reached: int  # runs with a value (a coverage not reached has none)
    baseline_reached: int


def sweep_conditions(conditions: Sequence[str]) -> list[tuple[str, str]]:
    """(condition, skill) of a sweep, weakest skill first, with a plain H<N> of the same size ("other") first;
    empty unless two or more ``H<N>-<skill>`` conditions of one size are present."""
    by_size: dict[str, list[tuple[str, str]]] = {}
    for name in conditions:
        match = _SKILLED.fullmatch(name)
        if match:
            by_size.setdefault(match.group(1), []).append((name, match.group(2)))
    sizes = [size for size, members in by_size.items() if len(members) >= 2]
    if not sizes:
        return []
    size = max(sizes, key=lambda s: len(by_size[s]))
    rank = {skill: k for k, skill in enumerate(SKILL_ORDER)}
    members = sorted(by_size[size], key=lambda item: (rank.get(item[1], len(SKILL_ORDER)), item[1]))
    return ([(size, "other")] if size in conditions else []) + members


def skill_points(env: str, groups: Mapping[str, Sequence[RunRecord]]) -> list[SkillPoint]:
    """Every measure of every sweep condition against H0 (empty when there is no sweep or no H0)."""
    members = sweep_conditions(list(groups))
    if BASELINE not in groups or not members:
        return []
    shortest = min(len(r.metrics["iteration"]) for records in groups.values() for r in records) - 1
    early = early_iterations(shortest)[-1]
    names = [BASELINE, *[m for m, _ in members]]
    profiles = {p.condition: p for p in seed_profiles(env, {c: groups[c] for c in names})}
    values: dict[str, dict[str, list[float]]] = {}
    reached = {c: [coverage_milestones(r, SWEEP_LEVELS) for r in groups[c]] for c in names}
    for level in SWEEP_LEVELS:
        values[f"coverage {round(level * 100)}%"] = {c: [m[level] for m in reached[c]] for c in names}
    values[f"mean fitness at {early}"] = {c: [float(r.metrics["mean_fitness"][early]) for r in groups[c]]
                                          for c in names}
    values[f"best fitness at {shortest}"] = {c: [float(r.metrics["best_fitness"][shortest]) for r in groups[c]]
                                             for c in names}
    points = []
    for condition, skill in members:
        profile = profiles.get(condition)
        for measure, by_condition in values.items():
            c = tested_comparison(compare(by_condition, [BASELINE, condition])[0])
            points.append(SkillPoint(
                env=env, condition=condition, skill=skill, runs=len(groups[condition]),
                baseline_runs=len(groups[BASELINE]),
                seed_mean_fitness=profile.seed_mean_fitness if profile else math.nan,
                seed_best_fitness=profile.seed_best_fitness if profile else math.nan,
                measure=measure, baseline_mean=c.row_mean, condition_mean=c.column_mean, difference=c.difference,
                ci_low=c.ci_low, ci_high=c.ci_high, cliffs_delta=c.cliffs_delta, p_value=c.p_value,
                condition_reached=c.column_n, baseline_reached=c.row_n,
            ))
    return points


def _cell(point: SkillPoint, digits: int) -> str:
    if not (point.condition_reached and point.baseline_reached):
        return (f"no comparison: reached by {point.condition_reached}/{point.runs} runs, {BASELINE} "
                f"{point.baseline_reached}/{point.baseline_runs}")
    interval = "" if not math.isfinite(point.ci_low) else " " + interval_text(point.ci_low, point.ci_high, digits)
    partial = "" if point.condition_reached == point.runs else f" ({point.condition_reached}/{point.runs} reached)"
    return (f"{point.difference:+.{digits}f}{interval}; δ {point.cliffs_delta:+.2f}; "
            f"p {p_value_text(point.p_value)}{partial}")


def sweep_table(points: Sequence[SkillPoint]) -> str:
    """One row per condition: its seeds, and each measure's difference from H0 with interval, delta and p."""
    measures = list(dict.fromkeys(p.measure for p in points))
    rows = []
    for condition in dict.fromkeys(p.condition for p in points):
        mine = {p.measure: p for p in points if p.condition == condition}
        first = next(iter(mine.values()))
        rows.append([condition, first.skill, f"{first.runs} / {first.baseline_runs}",
                     f"{number_cell(first.seed_mean_fitness)} (best {number_cell(first.seed_best_fitness)})",
                     *[_cell(mine[m], 1 if m.startswith("coverage") else 3) for m in measures]])
    return markdown_table(["condition", "skill", f"runs / {BASELINE} runs", "seeds' fitness (m)",
                           *[f"{m}, minus {BASELINE}" for m in measures]], rows)


def plot_sweep(points: Sequence[SkillPoint], env: str, path: Path) -> None:
    """One panel per kind of measure: the difference from H0 (with its interval) against the seeds' fitness."""
    plt = pyplot()
    measures = list(dict.fromkeys(p.measure for p in points))
    panels = [[m for m in measures if m.startswith("coverage")], [m for m in measures if m.startswith("mean")],
              [m for m in measures if m.startswith("best")]]
    titles = ("coverage delay (iterations)", "early mean fitness (m)", "best fitness (m)")
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.5), constrained_layout=True)
    conditions = list(dict.fromkeys(p.condition for p in points))
    fallback = {c: float(k) for k, c in enumerate(conditions)}  # no lineage: conditions in skill order
    has_fitness = all(math.isfinite(p.seed_mean_fitness) for p in points)
    for axis, group, title in zip(axes, panels, titles, strict=True):
        for k, measure in enumerate(group):
            mine = [p for p in points if p.measure == measure and p.condition_reached and p.baseline_reached]
            if has_fitness:  # a line from the weakest seeds to the fittest
                mine.sort(key=lambda p: p.seed_mean_fitness)
            if not mine:
                continue
            x = np.array([p.seed_mean_fitness if has_fitness else fallback[p.condition] for p in mine])
            x = x + (k - (len(group) - 1) / 2) * (0.004 if has_fitness else 0.08)  # side by side, not on top
            y = np.array([p.difference for p in mine])
            low = np.array([p.difference - p.ci_low if math.isfinite(p.ci_low) else 0.0 for p in mine])
            high = np.array([p.ci_high - p.difference if math.isfinite(p.ci_high) else 0.0 for p in mine])
            axis.errorbar(x, y, yerr=[low, high], marker="o", capsize=4, linestyle="-", label=measure)
            for xi, yi, p in zip(x, y, mine, strict=True):
                if k == 0:
                    axis.annotate(p.condition, (xi, yi), textcoords="offset points", xytext=(5, 5), fontsize=8)
        if not axis.lines:
            axis.text(0.5, 0.5, f"no value for both {BASELINE} and a condition", ha="center", va="center",
                      transform=axis.transAxes)
        axis.axhline(0.0, color="grey", linewidth=0.8)
        axis.set_title(f"{title}, minus {BASELINE}")
        axis.set_xlabel("seeds' mean fitness (m)" if has_fitness else "condition (weakest skill first)")
        if not has_fitness:
            axis.set_xticks(list(fallback.values()), conditions, rotation=20)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=8)
    figure.suptitle(f"{env.title()}: the seeding effect against the seeds' skill (bars: 95% bootstrap interval)")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def skill_sweep_section(env: str, groups: Mapping[str, Sequence[RunRecord]], out: Path, files: list[Path]) -> list[str]:
    """The report's "Seeds of several skills" lines for one environment (empty without a sweep)."""
    points = skill_points(env, groups)
    if not points:
        return []
    write_csv(out / "tables" / f"{env}-skill-sweep.csv", points, files)
    figure = out / "figures" / f"{env}-skill-sweep.png"
    plot_sweep(points, env, figure)
    files.append(figure)
    caption = (f"{env.title()}: each seeded condition's coverage delay, early mean fitness and best fitness minus "
               f"{BASELINE}'s, against its seeds' mean fitness (bars: 95% bootstrap interval of the difference).")
    return [
        "### Seeds of several skills", "",
        f"Conditions with the same number of seeds from cohorts of different skill, each against {BASELINE}: the "
        "difference in mean (condition minus "
        f"{BASELINE}) with its 95% bootstrap interval, Cliff's delta (δ) and the two-sided Mann-Whitney p; for a "
        "coverage, the iterations to reach it over the runs that reached it (a delay is positive). The seeds' fitness "
        "is their mean (and best) as the runs measured it in their initial evaluation: the skill on the search's own "
        "scale. Table `tables/" + f"{env}-skill-sweep.csv`.", "",
        sweep_table(points), "",
        f"![{caption}](figures/{figure.name})", "", f"*{caption}*", "",
    ]
