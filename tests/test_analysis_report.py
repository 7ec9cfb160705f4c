"""Analysis: measures against hand computation, the paper's test tables, and a full report of a tiny campaign."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_evolution_campaign import write_config, write_dataset

from evorobogami.cli import main as cli_main
from evorobogami.evolution.analysis.measures import (
    best_per_cell,
    coverage_milestones,
    default_skip,
    fitness_milestones,
    precision,
    reliability,
)
from evorobogami.evolution.analysis.report import build_report
from evorobogami.evolution.analysis.runs import RunRecord, load_runs
from evorobogami.evolution.analysis.stats import compare, difference_cell, direction, matrix_markdown, symbol_cell
from evorobogami.evolution.campaign import load_campaign, run_campaign
from evorobogami.evolution.errors import AnalysisError
from evorobogami.evolution.evaluation import SerialEvaluator
from evorobogami.evolution.run import RunConfig


def _grid(cells: dict[tuple[int, int], float]) -> np.ndarray:
    grid = np.full((20, 20), np.nan)
    for cell, value in cells.items():
        grid[cell] = value
    return grid


def test_reliability_and_precision_against_hand_computation():
    a = _grid({(0, 0): 0.5, (0, 1): -1.0})
    b = _grid({(0, 0): 1.0, (1, 1): 0.0})
    best = best_per_cell([a, b])
    assert np.isfinite(best).sum() == 3 and best[0, 0] == 1.0 and best[0, 1] == -1.0 and best[1, 1] == 0.0
    # Offset -2 m: (0.5 + 2) / (1 + 2) in (0, 0), 1 in (0, 1), nothing in (1, 1).
    assert reliability(a, best) == pytest.approx((2.5 / 3 + 1 + 0) / 3)
    assert precision(a, best) == pytest.approx((2.5 / 3 + 1) / 2)
    assert reliability(b, best) == pytest.approx(2 / 3)
    assert precision(b, best) == pytest.approx(1.0)


def _record(coverage, mean, iterations=None) -> RunRecord:
    count = len(coverage)
    metrics = {"iteration": np.arange(count, dtype=float), "coverage": np.array(coverage, dtype=float),
               "mean_fitness": np.array(mean, dtype=float)}
    config = RunConfig(env="ground", seed=0, iterations=iterations or count - 1)
    return RunRecord(path=Path("."), config=config, metrics=metrics, archive={"elites": []}, grid=_grid({}))


def test_milestones():
    record = _record([0.1, 0.3, 0.35, 0.5, 0.9], [-0.1, 0.5, 0.2, 0.6, 1.0])
    coverage = coverage_milestones(record)
    assert (coverage[0.3], coverage[0.4], coverage[0.5], coverage[0.9]) == (1, 3, 3, 4)
    fitness = fitness_milestones(record, skip=0)
    assert (fitness[0.3], fitness[0.5], fitness[0.6], fitness[0.9]) == (1, 1, 3, 4)
    after_dip = fitness_milestones(record, skip=2)
    assert (after_dip[0.3], after_dip[0.6]) == (3, 3)
    never = coverage_milestones(_record([0.1, 0.2], [0, 1]))
    assert math.isnan(never[0.3])
    negative = fitness_milestones(_record([0.1, 0.2], [-0.5, -0.2]), skip=0)
    assert all(math.isnan(v) for v in negative.values())
    assert default_skip(2000) == 25 and default_skip(10) == 0


def test_pairwise_tests_and_the_papers_table_layout():
    assert direction(1.0, 1.004) == "~" and direction(1.0, 1.006) == "+" and direction(-1.0, -1.2) == "-"
    results = compare({"H0": [1, 2, 3, 4, 5], "H5": [6, 7, 8, 9, 10], "H15": [1.001, 2, 3, 4, 5.0]},
                      ["H0", "H5", "H15"])
    by_pair = {(c.row, c.column): c for c in results}
    assert by_pair[("H0", "H5")].symbol == "+" and by_pair[("H0", "H5")].significant
    assert by_pair[("H0", "H5")].p_value == pytest.approx(0.0079, abs=1e-4)
    assert by_pair[("H0", "H15")].symbol == "~" and not by_pair[("H0", "H15")].significant
    assert by_pair[("H5", "H15")].symbol == "-"
    table = matrix_markdown(results, ["H0", "H5", "H15"], "A", symbol_cell).splitlines()
    assert table[0] == "| A | H5 | H15 |"
    assert table[2] == "| H0 | **+** | ~ |"
    assert table[3] == "| H5 |  | **-** |"
    assert difference_cell(by_pair[("H0", "H5")]) == "**+5.0**"
    missing = compare({"H0": [1.0], "H5": [math.nan]}, ["H0", "H5"])[0]
    assert missing.symbol == "n/a" and math.isnan(missing.p_value)


CAMPAIGN = """
name = "analysis"
designs = "designs.json"
environments = ["ground", "sine"]
conditions = ["H0", {name = "H2", humans = 2}, {name = "H4", humans = 4, max_per_participant = 2}]
repeats = 2
seed = 3
iterations = 3
batch_size = 4
initial_population = 6
duration_s = 0.5
"""


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaign")
    write_dataset(folder / "designs.json")
    config = load_campaign(write_config(folder, CAMPAIGN))
    run_campaign(config, folder / "runs", evaluator=SerialEvaluator(), progress=False)
    (folder / "runs" / "stray" / "run.json").parent.mkdir()
    (folder / "runs" / "stray" / "run.json").write_text("{}")  # an unfinished or foreign folder is left out
    return build_report(folder / "runs", folder / "report"), folder / "report"


def test_report_has_every_figure_and_table(report):
    result, out = report
    assert result.runs == 12
    expected = []
    for env in ("ground", "sine"):
        expected += [f"figures/{env}-{name}.png" for name in ("curves", "boxes", "archives")]
        expected += [f"tables/{env}-{name}.csv" for name in
                     ("final", "summary", "coverage-milestones", "fitness-milestones", "mannwhitney-fitness",
                      "mannwhitney-coverage")]
        expected += [f"best-elites/{env}-{c}.json" for c in ("H0", "H2", "H4")]
        expected += [f"gifs/{env}-{c}.gif" for c in ("H0", "H2", "H4")]
    for name in expected:
        path = out / name
        assert path.exists() and path.stat().st_size > 0, name
        assert path in result.files
    for png in out.glob("figures/*.png"):
        with Image.open(png) as image:
            assert image.format == "PNG" and image.width > 400
    for gif in out.glob("gifs/*.gif"):
        with Image.open(gif) as image:
            assert image.format == "GIF" and image.n_frames >= 2
    text = (out / "report.md").read_text()
    for name in expected:
        if not name.startswith("tables/"):
            assert f"({name})" in text, name
    for heading in ("## Ground", "## Sine", "### Pairwise Mann-Whitney U tests", "### Iterations to reach a coverage",
                    "### Iterations to reach a fraction of the final mean fitness", "### Best elites"):
        assert heading in text
    assert any("unfinished runs left out" in note for note in result.notes)


def test_report_tables_hold_one_row_per_run_or_pair(report):
    _, out = report
    with open(out / "tables/ground-final.csv") as handle:
        final = list(csv.DictReader(handle))
    assert len(final) == 6 and {row["condition"] for row in final} == {"H0", "H2", "H4"}
    for row in final:
        assert 0 < float(row["reliability"]) <= float(row["precision"]) <= 1
    with open(out / "tables/ground-mannwhitney-fitness.csv") as handle:
        tests = list(csv.DictReader(handle))
    assert len(tests) == 2 * 3  # A and B, three pairs each
    assert {(row["row"], row["column"]) for row in tests} == {("H0", "H2"), ("H0", "H4"), ("H2", "H4")}
    with open(out / "tables/sine-coverage-milestones.csv") as handle:
        assert len(list(csv.DictReader(handle))) == 6
    runs = load_runs(out.parent / "runs")
    assert runs.condition_order == ["H0", "H2", "H4"] and runs.environments == ["ground", "sine"]


def test_analyze_cli_and_its_errors(report, tmp_path: Path, capsys):
    _, out = report
    assert cli_main(["analyze", str(out.parent / "runs"), "--out", str(tmp_path / "again"), "--no-gifs"]) == 0
    assert "analyze: 12 runs" in capsys.readouterr().out
    assert not (tmp_path / "again" / "gifs").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli_main(["analyze", str(empty), "--out", str(tmp_path / "r")]) == 2
    assert "holds no finished runs" in capsys.readouterr().err
    with pytest.raises(AnalysisError, match="does not exist"):
        build_report(tmp_path / "missing", tmp_path / "r")
