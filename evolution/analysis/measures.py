"""Measures of runs: the final archive's (Mouret and Clune 2015) and the milestones over iterations.

Global performance: the best fitness in a run's final archive. Reliability and
precision compare a run's archive with the best fitness found in each cell by
any run of the same environment (all conditions, all repeats): reliability is
the mean, over every cell some run filled, of the run's fitness there over that
best (0 where the run left the cell empty); precision is the same mean over
the cells the run filled. Fitness can be negative, so both ratios are taken of
fitness minus the QD-score offset (-2 m, below any reachable fitness), which
keeps every ratio in (0, 1] and equal to 1 where the run holds the best.

Milestones: the first iteration at which coverage reaches x of the map, and
the first iteration, after the initial dip (``skip`` iterations, the paper's
25 of 2000), at which the archive's mean fitness reaches x of the run's final
mean fitness; NaN when never reached, or when the final mean fitness is not
positive (a percentage of it means nothing then).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from evorobogami.evolution.analysis.runs import RunRecord
from evorobogami.evolution.archive import QD_SCORE_OFFSET_M

MILESTONE_LEVELS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
PAPER_SKIP_ITERATIONS, PAPER_ITERATIONS = 25, 2000
FINAL_MEASURES = (
    "qd_score", "global_performance", "reliability", "precision",
    "coverage", "mean_fitness", "elite_mean_fitness",
)


def default_skip(iterations: int) -> int:
    """The paper's 25 of 2000 iterations, scaled to a run's length."""
    return round(iterations * PAPER_SKIP_ITERATIONS / PAPER_ITERATIONS)


def best_per_cell(grids: Iterable[np.ndarray]) -> np.ndarray:
    """Cell-wise best fitness over archives (NaN where every archive is empty)."""
    stack = np.stack(list(grids))
    best = np.full(stack.shape[1:], np.nan)
    filled = ~np.all(np.isnan(stack), axis=0)
    best[filled] = np.nanmax(stack[:, filled], axis=0)
    return best


def _ratios(grid: np.ndarray, best: np.ndarray, offset: float) -> np.ndarray:
    cells = ~np.isnan(best)
    values = np.where(np.isnan(grid[cells]), 0.0, grid[cells] - offset)
    ratios: np.ndarray = values / (best[cells] - offset)
    return ratios


def reliability(grid: np.ndarray, best: np.ndarray, offset: float = QD_SCORE_OFFSET_M) -> float:
    ratios = _ratios(grid, best, offset)
    return float(ratios.mean()) if ratios.size else math.nan


def precision(grid: np.ndarray, best: np.ndarray, offset: float = QD_SCORE_OFFSET_M) -> float:
    filled = ~np.isnan(grid) & ~np.isnan(best)
    if not filled.any():
        return math.nan
    return float(((grid[filled] - offset) / (best[filled] - offset)).mean())


def first_reaching(iterations: np.ndarray, values: np.ndarray, threshold: float, start: int = 0) -> float:
    """The first iteration >= ``start`` whose value is at least ``threshold``; NaN if none."""
    reached = (iterations >= start) & (values >= threshold)
    return float(iterations[np.argmax(reached)]) if reached.any() else math.nan


def coverage_milestones(record: RunRecord, levels: Sequence[float] = MILESTONE_LEVELS) -> dict[float, float]:
    iterations, coverage = record.metrics["iteration"], record.metrics["coverage"]
    # A hair below the level, so 30% of 400 cells (exactly 120) counts despite rounding in coverage.
    return {level: first_reaching(iterations, coverage, level - 1e-12) for level in levels}


def fitness_milestones(
    record: RunRecord, skip: int, levels: Sequence[float] = MILESTONE_LEVELS
) -> dict[float, float]:
    iterations, mean = record.metrics["iteration"], record.metrics["mean_fitness"]
    final = float(mean[-1])
    if not final > 0:
        return {level: math.nan for level in levels}
    return {level: first_reaching(iterations, mean, level * final, start=skip) for level in levels}


def final_measures(record: RunRecord, best: np.ndarray) -> dict[str, float]:
    return {
        "qd_score": record.final("qd_score"),
        "global_performance": record.final("best_fitness"),
        "reliability": reliability(record.grid, best),
        "precision": precision(record.grid, best),
        "coverage": record.final("coverage"),
        "mean_fitness": record.final("mean_fitness"),
        "elite_mean_fitness": record.final("elite_mean_fitness"),
    }
