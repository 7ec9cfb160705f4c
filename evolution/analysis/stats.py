"""Pairwise Mann-Whitney U tests between conditions, laid out like the paper's tables.

For each pair (row condition before column condition, in campaign order) the
cell says how the column compares with the row: "+" the column's mean is
larger, "-" smaller, "~" the difference is under 0.5% of the smaller of the
two (in absolute value); a two-sided Mann-Whitney U test
(``scipy.stats.mannwhitneyu``) at p < 0.05 marks the difference significant
(bold in the Markdown tables, ``significant`` in the CSV). For the coverage
milestones the cell is the difference in mean iterations, column minus row.

Every comparison also carries an effect size and an interval, which a p-value
at a handful of runs cannot replace: Cliff's delta (``cliffs_delta``: the
share of (column, row) pairs of runs where the column's value is larger,
minus the share where it is smaller; -1 to 1, the rank-biserial correlation
of the same U test) and a 95% bootstrap interval of the difference in means
(``scipy.stats.bootstrap``, percentile method, 9,999 resamples of each side
separately, seeded with ``BOOTSTRAP_SEED`` so a report is the same each time
it is made). With 2 runs a side the interval is the range of the few possible
resampled differences: read it as the spread of the runs, not as a
confidence statement; with 5-10 a side it is the usual percentile interval.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import bootstrap, mannwhitneyu

from evorobogami.evolution.analysis.tables import interval_text, markdown_table, p_value_text

ALPHA = 0.05
SAME_TOLERANCE = 0.005
CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 2022


@dataclass(frozen=True)
class Comparison:
    row: str
    column: str
    row_mean: float
    column_mean: float
    difference: float  # column mean minus row mean
    symbol: str  # "+", "-", "~" or "n/a"
    p_value: float
    significant: bool
    row_n: int
    column_n: int
    cliffs_delta: float = math.nan  # P(column > row) - P(column < row) over pairs of runs; NaN without values
    ci_low: float = math.nan  # 95% bootstrap interval of ``difference``; NaN with fewer than 2 values a side
    ci_high: float = math.nan

    def interval_text(self, digits: int = 1) -> str:
        """``[low, high]`` of the difference, or "n/a"."""
        return interval_text(self.ci_low, self.ci_high, digits)


def cliffs_delta(column: ArrayLike, row: ArrayLike) -> float:
    """Cliff's delta of ``column`` against ``row``: (#pairs column > row - #pairs column < row) / all pairs."""
    a, b = np.asarray(row, dtype=float), np.asarray(column, dtype=float)
    if not (a.size and b.size):
        return math.nan
    signs = np.sign(b[:, None] - a[None, :])
    return float(signs.mean())


def _mean_difference(column: np.ndarray, row: np.ndarray, axis: int = -1) -> np.ndarray:
    difference: np.ndarray = np.mean(column, axis=axis) - np.mean(row, axis=axis)
    return difference


def difference_interval(column: ArrayLike, row: ArrayLike, confidence: float = CONFIDENCE,
                        seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """A percentile bootstrap interval of mean(column) - mean(row), each side resampled on its own (seeded)."""
    a, b = np.asarray(row, dtype=float), np.asarray(column, dtype=float)
    if a.size < 2 or b.size < 2:
        return math.nan, math.nan
    if np.ptp(a) == 0 and np.ptp(b) == 0:  # nothing to resample: the difference is what it is
        value = float(b.mean() - a.mean())
        return value, value
    result = bootstrap((b, a), _mean_difference, n_resamples=BOOTSTRAP_RESAMPLES, confidence_level=confidence,
                       method="percentile", vectorized=True, paired=False, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def direction(row_mean: float, column_mean: float, tolerance: float = SAME_TOLERANCE) -> str:
    if not (math.isfinite(row_mean) and math.isfinite(column_mean)):
        return "n/a"
    if abs(column_mean - row_mean) < tolerance * min(abs(row_mean), abs(column_mean)):
        return "~"
    return "+" if column_mean > row_mean else "-"


def compare(values: Mapping[str, Sequence[float]], conditions: Sequence[str], alpha: float = ALPHA) -> list[Comparison]:
    """Every pair (i < j) of ``conditions`` that has values; NaN values (e.g. never reached) are dropped."""
    cleaned = {name: np.asarray([v for v in values.get(name, []) if math.isfinite(v)], dtype=float)
               for name in conditions}
    results = []
    for i, row in enumerate(conditions):
        for column in conditions[i + 1:]:
            a, b = cleaned[row], cleaned[column]
            row_mean = float(a.mean()) if a.size else math.nan
            column_mean = float(b.mean()) if b.size else math.nan
            p_value = math.nan
            if a.size and b.size:
                p_value = float(mannwhitneyu(b, a, alternative="two-sided").pvalue)
            low, high = difference_interval(b, a)
            results.append(
                Comparison(
                    row=row, column=column, row_mean=row_mean, column_mean=column_mean,
                    difference=column_mean - row_mean, symbol=direction(row_mean, column_mean),
                    p_value=p_value, significant=bool(math.isfinite(p_value) and p_value < alpha),
                    row_n=int(a.size), column_n=int(b.size), cliffs_delta=cliffs_delta(b, a),
                    ci_low=low, ci_high=high,
                )
            )
    return results


def symbol_cell(comparison: Comparison) -> str:
    return f"**{comparison.symbol}**" if comparison.significant else comparison.symbol


def difference_cell(comparison: Comparison) -> str:
    text = comparison.symbol if comparison.symbol in ("~", "n/a") else f"{comparison.difference:+.1f}"
    return f"**{text}**" if comparison.significant else text


def matrix_markdown(
    comparisons: Sequence[Comparison],
    conditions: Sequence[str],
    corner: str,
    cell: Callable[[Comparison], str] = symbol_cell,
) -> str:
    """The paper's upper-triangular layout: rows are all conditions but the last, columns all but the first."""
    lookup = {(c.row, c.column): c for c in comparisons}
    rows, columns = list(conditions[:-1]), list(conditions[1:])
    body = [[row, *[cell(lookup[(row, column)]) if (row, column) in lookup else "" for column in columns]]
            for row in rows]
    return markdown_table([corner, *columns], body)


def comparison_table(comparisons: Sequence[Comparison], what: str, digits: int = 3) -> str:
    """Every comparison on one line: the means, the difference with its bootstrap interval, Cliff's delta, p."""
    rows = []
    for c in comparisons:
        if not (c.row_n and c.column_n):
            continue
        difference = f"{c.difference:+.{digits}f}"
        rows.append([c.row, c.column, f"{c.row_mean:.{digits}f} (n={c.row_n})",
                     f"{c.column_mean:.{digits}f} (n={c.column_n})",
                     f"**{difference}**" if c.significant else difference, c.interval_text(digits),
                     f"{c.cliffs_delta:+.2f}", p_value_text(c.p_value)])
    return markdown_table(["row", "column", "row mean", "column mean", f"difference ({what})",
                           f"{round(CONFIDENCE * 100)}% bootstrap interval", "Cliff's delta", "p"], rows)
