"""The reports' files: one writer each for CSV and Markdown tables, figures and text, for every report.

Also the two helpers every report shares: ``number_cell`` (a number as a
table cell) and ``pyplot`` (matplotlib on its file-only Agg backend).

Every file is written atomically (``evorobogami.files.atomic_write_bytes``): a
full disk leaves the previous file or none, never a partial or empty one.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from evorobogami.files import atomic_write_bytes

if TYPE_CHECKING:
    from _typeshed import DataclassInstance
    from matplotlib.figure import Figure


def write_csv(path: Path, rows: Sequence[Mapping[str, object] | DataclassInstance], files: list[Path]) -> None:
    """Write ``rows`` (columns from the first row) to ``path`` and add it to the report's ``files``.

    A row is a mapping, or a dataclass whose fields are the columns in their order.
    """
    table = [row if isinstance(row, Mapping) else dataclasses.asdict(row) for row in rows]
    buffer = io.StringIO(newline="")
    writer = csv.DictWriter(buffer, fieldnames=list(table[0]) if table else [], lineterminator="\n")
    writer.writeheader()
    writer.writerows(table)
    write_text(path, buffer.getvalue())
    files.append(path)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table (cells already formatted as text)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def number_cell(value: float | None, digits: int = 3) -> str:
    """A number as a table cell with ``digits`` decimals; "n/a" for None, NaN or an infinity."""
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def interval_text(low: float, high: float, digits: int = 1) -> str:
    """An interval as ``[+low, +high]`` with ``digits`` decimals (signed: it is of a difference); "n/a" when an end
    is NaN (too few runs for a bootstrap)."""
    return f"[{low:+.{digits}f}, {high:+.{digits}f}]" if math.isfinite(low) and math.isfinite(high) else "n/a"


def p_value_text(p_value: float | None) -> str:
    """A p-value as text: two decimals from 0.1, three below it (0.048 does not read as 0.05), two significant
    digits below 0.001 ("0.00046", "1.1e-05"), so that a small p never reads as 0.00; "n/a" for None or NaN."""
    if p_value is None or not math.isfinite(p_value):
        return "n/a"
    if p_value >= 0.1:
        return f"{p_value:.2f}"
    return f"{p_value:.3f}" if p_value >= 0.001 else f"{p_value:.2g}"


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend (files only, never a window), imported when a report first draws.

    The one place that picks the backend: every report draws through it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_text(path: Path, text: str) -> None:
    """A report's text file (its folder made if need be), UTF-8."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, text.encode("utf-8"), what="a report file")


def save_figure(figure: Figure, path: Path, **options: Any) -> None:
    """``figure.savefig(path, **options)``, drawn in memory first so that only a whole file is ever written."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format=path.suffix.lstrip(".") or "png", **options)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue(), what="a report file")
