"""Pairwise Mann-Whitney U tests between conditions, laid out like the paper's tables.

For each pair (row condition before column condition, in campaign order) the
cell says how the column compares with the row: "+" the column's mean is
larger, "-" smaller, "~" the difference is under 0.5% of the smaller of the
two (in absolute value); a two-sided Mann-Whitney U test
(``scipy.stats.mannwhitneyu``) at p < 0.05 marks the difference significant
(bold in the Markdown tables, ``significant`` in the CSV). For the coverage
milestones the cell is the difference in mean iterations, column minus row.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import mannwhitneyu

from evorobogami.evolution.analysis.tables import markdown_table

ALPHA = 0.05
SAME_TOLERANCE = 0.005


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
            results.append(
                Comparison(
                    row=row, column=column, row_mean=row_mean, column_mean=column_mean,
                    difference=column_mean - row_mean, symbol=direction(row_mean, column_mean),
                    p_value=p_value, significant=bool(math.isfinite(p_value) and p_value < alpha),
                    row_n=int(a.size), column_n=int(b.size),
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
