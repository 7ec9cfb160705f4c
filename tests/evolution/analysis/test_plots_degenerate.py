"""The report's figures where the data is thin: they say so, rather than draw something that misleads.

Each test captures the real matplotlib figure the report would save (the
module's ``save_figure`` is wrapped) and reads what is on it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from evorobogami.evolution.analysis import lineage_report, paper, plots, tables


@pytest.fixture
def saved(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    figures: list[Any] = []

    def keep(figure: Any, path: Path, **kwargs: Any) -> None:
        figures.append(figure)
        tables.save_figure(figure, path, **kwargs)

    for module in (lineage_report, plots, paper):
        if hasattr(module, "save_figure"):
            monkeypatch.setattr(module, "save_figure", keep)
    return figures


def _record(identifier: int, operator: str, fitness: float, parents: tuple[int, ...] = ()) -> Any:
    return lineage_report.LineageRecord(id=identifier, iteration=0 if not parents else 3, parents=parents,
                                        operator=operator, origin="P01:4" if operator == "human" else "",
                                        fitness=fitness, cell=5, entered=True,
                                        human_share=1.0 if operator == "human" else 0.0,
                                        human_ancestor=operator == "human")


def test_a_best_elite_without_ancestors_is_said_in_words(saved: list[Any], tmp_path: Path) -> None:
    seed = _record(1, "human", 0.31)
    child = _record(2, "sbx+mutation", 0.35, parents=(1,))
    trees = {"H5": [(seed, 0)], "H25": [(child, 0), (seed, 1)]}
    lineage_report._plot("ground", {"H5": [np.zeros(3)], "H25": [np.ones(3)]}, trees, tmp_path / "lineage.png")
    (figure,) = saved
    _share, alone, with_tree = figure.axes[:3]
    words = " ".join(text.get_text() for text in alone.texts)
    assert "a human seed (P01:4)" in words and "no ancestors" in words and "+0.310 m" in words
    assert not alone.collections and not alone.lines  # no lone point on an empty axis
    assert with_tree.collections and not with_tree.texts  # a real tree is still drawn


def test_box_plots_name_n_and_show_few_runs_as_dots(saved: list[Any], tmp_path: Path) -> None:
    measures = [name for name, _label in plots.BOXES]
    few = {m: {"H0": [1.0, 2.0], "H5": [1.5, 2.5]} for m in measures}
    plots.plot_boxes(few, ["H0", "H5"], "ground", tmp_path / "few.png")
    many = {m: {"H0": [1.0, 2.0, 3.0, 4.0, 5.0], "H5": [2.0, 3.0, 4.0, 5.0, 6.0]} for m in measures}
    plots.plot_boxes(many, ["H0", "H5"], "ground", tmp_path / "many.png")
    few_figure, many_figure = saved
    for figure, n in ((few_figure, 2), (many_figure, 5)):
        for axis in figure.axes:
            assert [label.get_text() for label in axis.get_xticklabels()] == [f"H0\nn={n}", f"H5\nn={n}"]
    first = few_figure.axes[0]
    assert len(first.collections[0].get_offsets()) == 2  # a dot per run
    assert "a dot per run" in few_figure._suptitle.get_text()
    assert "median" in many_figure._suptitle.get_text() and len(many_figure.axes[0].lines) >= 10  # boxes


def test_the_coverage_axis_ends_with_the_data(saved: list[Any], tmp_path: Path) -> None:
    figures = paper.load_paper()
    curves = {"H0": np.linspace(0.05, 0.3, 11)}
    assert paper.plot_coverage_against_paper(curves, figures, "ground", tmp_path / "coverage.png", runs={"H0": 2})
    (figure,) = saved
    axis = figure.axes[0]
    assert axis.get_xlim()[1] == pytest.approx(10 * 1.05)
    later = " ".join(text.get_text() for text in axis.texts)
    milestones = figures.milestones["coverage"]["ground"]["H0"]
    assert all(f"H0 {round(level * 100)}% at {it:g}" in later for level, it in milestones.items() if it > 10.5)
