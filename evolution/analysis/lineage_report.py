"""The lineage part of ``analyze``: does the human genetic material survive (``evolution.lineage`` defines it)?

Per environment, from each run's ``lineage.csv``:

- ``figures/ENV-lineage.png``: the archive's mean human-ancestry share over
  iterations per condition (mean over repeats, +-1 std), and for each
  condition's best elite its family tree back to the initial designs
  (ancestors at their iteration and fitness, coloured by their share; human
  seeds as stars, random ones as squares);
- ``tables/ENV-lineage.csv``: per run the final archive's mean share, the
  fraction of its elites with any human ancestor, and the best elite's share;
- ``tables/ENV-CONDITION-best-ancestors.csv``: that elite's ancestors (id,
  iteration, operator, origin, fitness, share, generations back).

Runs without ``lineage.csv`` (made before lineage was recorded) are left out
with a note.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evorobogami.evolution.analysis.tables import markdown_table, pyplot, save_figure, write_csv
from evorobogami.evolution.lineage import LineageRecord, read_lineage_rows
from evorobogami.evolution.run_folder import LINEAGE_FILE


def read_lineage(run_dir: Path) -> list[LineageRecord] | None:
    """A run's lineage rows in order, or None where the run has no ``lineage.csv``; a bad row names its line."""
    if not os.path.lexists(Path(run_dir) / LINEAGE_FILE):
        return None
    return read_lineage_rows(run_dir)


def elites_over_iterations(records: list[LineageRecord]) -> list[dict[int, LineageRecord]]:
    """The archive (cell -> elite record) after each iteration, replayed from the ``entered`` rows."""
    archive: dict[int, LineageRecord] = {}
    states: list[dict[int, LineageRecord]] = []
    iteration = 0
    for record in records:
        while record.iteration > iteration:
            states.append(dict(archive))
            iteration += 1
        if record.entered:
            archive[record.cell] = record
    states.append(dict(archive))
    return states


def share_curve(records: list[LineageRecord]) -> np.ndarray:
    """The archive's mean human-ancestry share after each iteration (NaN while empty)."""
    return np.array([np.mean([e.human_share for e in state.values()]) if state else math.nan
                     for state in elites_over_iterations(records)])


def ancestors(records: list[LineageRecord], elite_id: int) -> list[tuple[LineageRecord, int]]:
    """Every ancestor of an individual with its generations back (the shortest path), itself first at 0."""
    by_id = {r.id: r for r in records}
    depth = {elite_id: 0}
    queue = [elite_id]
    for current in queue:
        for parent in by_id[current].parents:
            if parent not in depth:
                depth[parent] = depth[current] + 1
                queue.append(parent)
    return sorted(((by_id[i], d) for i, d in depth.items()), key=lambda pair: (pair[1], pair[0].id))


@dataclass
class RunLineage:
    condition: str
    seed: int
    run: str
    records: list[LineageRecord]

    @property
    def final(self) -> dict[int, LineageRecord]:
        return elites_over_iterations(self.records)[-1]

    def summary(self) -> LineageSummary:
        final = list(self.final.values())
        best = max(final, key=lambda r: r.fitness)
        return LineageSummary(
            condition=self.condition, seed=self.seed, run=self.run, elites=len(final),
            mean_human_share=float(np.mean([e.human_share for e in final])),
            fraction_with_human_ancestor=float(np.mean([e.human_ancestor for e in final])),
            best_id=best.id, best_fitness=best.fitness, best_human_share=best.human_share,
        )


@dataclass(frozen=True, kw_only=True)
class LineageSummary:
    """One run's final archive by human ancestry (a row of ``ENV-lineage.csv``); fitness in metres."""

    condition: str
    seed: int
    run: str
    elites: int
    mean_human_share: float
    fraction_with_human_ancestor: float
    best_id: int
    best_fitness: float
    best_human_share: float



def _plot(env: str, curves: dict[str, list[np.ndarray]], trees: dict[str, list[tuple[LineageRecord, int]]],
          path: Path) -> None:
    from matplotlib.colors import Normalize

    plt = pyplot()

    count = 1 + len(trees)
    figure, axes = plt.subplots(1, count, figsize=(4.2 * count, 3.6), constrained_layout=True, squeeze=False)
    palette = plt.get_cmap("tab10")
    axis = axes[0][0]
    for k, (condition, runs) in enumerate(curves.items()):
        length = min(len(c) for c in runs)
        values = np.array([c[:length] for c in runs])
        mean, spread = np.nanmean(values, axis=0), np.nanstd(values, axis=0)
        axis.plot(range(length), mean, color=palette(k % 10), label=f"{condition} (n={len(runs)})")
        axis.fill_between(range(length), mean - spread, mean + spread, color=palette(k % 10), alpha=0.2, linewidth=0)
    axis.set_xlabel("iteration")
    axis.set_ylabel("archive's mean human-ancestry share")
    axis.set_ylim(-0.02, 1.02)
    axis.xaxis.get_major_locator().set_params(integer=True)  # iterations are whole numbers
    axis.grid(alpha=0.3)
    axis.legend(fontsize="small")
    cmap = plt.get_cmap("coolwarm")
    for axis, (condition, tree) in zip(axes[0][1:], trees.items(), strict=True):
        if len(tree) == 1:  # the best elite is an initial design: no ancestors, nothing to draw but one point
            _say_no_ancestors(axis, condition, tree[0][0])
            continue
        by_id = {r.id: r for r, _d in tree}
        for record, _depth in tree:
            for parent in record.parents:
                if parent in by_id:
                    axis.plot([by_id[parent].iteration, record.iteration], [by_id[parent].fitness, record.fitness],
                              color="0.75", linewidth=0.6, zorder=1)
        for marker, picked in (("*", [r for r, _d in tree if r.operator == "human"]),
                               ("s", [r for r, _d in tree if r.operator == "random"]),
                               ("o", [r for r, _d in tree if r.operator not in ("human", "random")])):
            if picked:
                axis.scatter([r.iteration for r in picked], [r.fitness for r in picked],
                             c=[r.human_share for r in picked], cmap=cmap, vmin=0, vmax=1, marker=marker,
                             s=70 if marker == "*" else 18, edgecolors="black", linewidths=0.3, zorder=2)
        best = tree[0][0]
        axis.scatter([best.iteration], [best.fitness], marker="o", s=90, facecolors="none", edgecolors="black",
                     zorder=3)
        axis.set_title(f"{condition}: best elite's ancestors ({len(tree) - 1})", fontsize="small")
        axis.set_xlabel("iteration")
        axis.set_ylabel("fitness (m)")
        axis.grid(alpha=0.3)
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=Normalize(0, 1))
    if trees:
        figure.colorbar(mappable, ax=axes[0][1:].tolist(), label="human-ancestry share")
    figure.suptitle(f"{env.title()}: human genetic material in the archive (*: human seed, square: random)")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def _say_no_ancestors(axis: Any, condition: str, elite: LineageRecord) -> None:
    """The panel of a best elite that is an initial design, in words instead of one point on an empty axis."""
    what = f"a human seed ({elite.origin})" if elite.operator == "human" else f"an initial {elite.operator} design"
    axis.text(0.5, 0.5, f"The best elite ({elite.fitness:+.3f} m) is\n{what}\nfrom iteration {elite.iteration}:\n"
              "it has no ancestors to draw.\nEvolution found nothing fitter.", ha="center", va="center",
              transform=axis.transAxes, fontsize="small", wrap=True)
    axis.set_title(f"{condition}: best elite's ancestors (0)", fontsize="small")
    axis.set_xticks([])
    axis.set_yticks([])


def lineage_section(groups: dict[str, list[Any]], env: str, runs_dir: Path, out: Path, files: list[Path],
                    notes: list[str]) -> list[str]:
    """The report's lineage lines for one environment; ``groups``: condition -> RunRecords (analysis.runs)."""
    runs: dict[str, list[RunLineage]] = {}
    missing = 0
    for condition, records in groups.items():
        for record in records:
            rows = read_lineage(record.path)
            if not rows:
                missing += 1
                continue
            runs.setdefault(condition, []).append(RunLineage(condition, record.config.seed,
                                                             record.path.relative_to(runs_dir).as_posix(), rows))
    if missing:
        notes.append(f"{env}: {missing} runs have no {LINEAGE_FILE} (made before lineage was recorded); "
                     "left out of the lineage section")
    if not runs:
        return []
    summaries = [r.summary() for lineages in runs.values() for r in lineages]
    write_csv(out / "tables" / f"{env}-lineage.csv", summaries, files)
    trees, lines = {}, ["### Human genetic material (lineage)", ""]
    table = []
    for condition, lineages in runs.items():
        mine = [s for s in summaries if s.condition == condition]
        best_run = max(lineages, key=lambda r: r.summary().best_fitness)
        best = best_run.summary()
        tree = ancestors(best_run.records, best.best_id)
        trees[condition] = tree
        ancestor_rows = [{"id": r.id, "generations_back": d, "iteration": r.iteration, "operator": r.operator,
                 "origin": r.origin, "parents": ";".join(map(str, r.parents)), "fitness": r.fitness,
                 "human_share": r.human_share} for r, d in tree]
        write_csv(out / "tables" / f"{env}-{condition}-best-ancestors.csv", ancestor_rows, files)
        table.append([
            condition, str(len(lineages)), _mean_std([s.mean_human_share for s in mine]),
            _mean_std([s.fraction_with_human_ancestor for s in mine]),
            f"{best.best_fitness:.4f} (seed {best_run.seed}, id {best.best_id})",
            f"{best.best_human_share:.3f}", _describe_ancestors(tree),
        ])
    path = out / "figures" / f"{env}-lineage.png"
    _plot(env, {c: [share_curve(r.records) for r in lineages] for c, lineages in runs.items()}, trees, path)
    files.append(path)
    header = ["condition", "runs", "final share", "elites with a human ancestor", "best elite (m)", "its share",
              "its ancestors"]
    lines += [f"![{env} lineage](figures/{path.name})", "",
              f"*{env.title()}: the archive's mean human-ancestry share over iterations, and each condition's best "
              "elite with its ancestors (iteration, fitness; colour: share).*", "",
              markdown_table(header, table), "",
              "Human-ancestry share: the fraction of an elite's genes inherited from human seeds through the "
              "recorded crossovers (SBX weighted per gene by closeness to each parent) and mutations; mean ± std over "
              "repeats of the final archive's mean. The ancestors of each best elite are listed in "
              f"`tables/{env}-CONDITION-best-ancestors.csv`.", ""]
    return lines


def _mean_std(values: list[float]) -> str:
    return f"{np.mean(values):.3f} ± {np.std(values):.3f}" if values else "n/a"


def _describe_ancestors(tree: list[tuple[LineageRecord, int]]) -> str:
    """"N (h human / r random seeds: participant:version fitness, ...)", or what the elite itself is."""
    elite = tree[0][0]
    if elite.operator in ("human", "random"):
        return f"none: an initial {elite.operator} design" + (f" ({elite.origin})" if elite.operator == "human" else "")
    seeds = [r for r, depth in tree if depth > 0 and r.operator in ("human", "random")]
    humans = [r for r in seeds if r.operator == "human"]
    listed = ", ".join(f"{r.origin} {r.fitness:+.3f}" for r in humans[:5]) + (" ..." if len(humans) > 5 else "")
    return f"{len(tree) - 1} ({len(humans)} human / {len(seeds) - len(humans)} random seeds" + \
        (f": {listed})" if humans else ")")
