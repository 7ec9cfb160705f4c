"""Analysis: measures against hand computation, the paper's test tables, and a full report of a tiny campaign."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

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
from evorobogami.evolution.archive import FinalArchive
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
    return RunRecord(path=Path("."), config=config, metrics=metrics, archive=FinalArchive(elites=()), grid=_grid({}))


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


# On one worker (pytest-xdist's --dist loadgroup): the campaign behind ``report`` is run once, not once a worker.
pytestmark = pytest.mark.xdist_group("analysis-report")


@pytest.fixture(scope="module")
def report(tmp_path_factory, write_dataset, write_config):
    folder = tmp_path_factory.mktemp("campaign")
    write_dataset(folder / "designs.json")
    config = load_campaign(write_config(folder, CAMPAIGN))
    run_campaign(config, folder / "runs", evaluator=SerialEvaluator(), progress=False)
    (folder / "runs" / "stray" / "run.json").parent.mkdir()
    (folder / "runs" / "stray" / "run.json").write_text("{}")  # an unfinished or foreign folder is left out
    return build_report(folder / "runs", folder / "report"), folder / "report"


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


def _coverage_run(condition: str, reach: dict[float, int], seed: int, iterations: int = 10) -> RunRecord:
    """A run whose coverage first reaches each level at the given iteration (test input, not results)."""
    coverage = np.zeros(iterations + 1)
    for level, iteration in sorted(reach.items()):
        coverage[iteration:] = np.maximum(coverage[iteration:], level)
    humans = int(condition[1:])
    config = RunConfig(env="sine", seed=seed, iterations=iterations, humans=humans,
                       designs="d.json" if humans else None, condition=condition)
    metrics = {"iteration": np.arange(iterations + 1, dtype=float), "coverage": coverage,
               "mean_fitness": np.linspace(0, 1, iterations + 1), "best_fitness": np.linspace(1, 2, iterations + 1)}
    return RunRecord(path=Path("."), config=config, metrics=metrics, archive=FinalArchive(elites=()), grid=_grid({}))


def test_seeded_conditions_against_h0_in_words_beside_the_paper():
    from scipy.stats import mannwhitneyu

    from evorobogami.evolution.analysis.paper import load_paper
    from evorobogami.evolution.analysis.seeding_effect import early_fitness, milestone_effects, smallest_p_value

    groups = {
        "H0": [_coverage_run("H0", {0.3: 1, 0.5: 3}, 1), _coverage_run("H0", {0.3: 2, 0.5: 4}, 2)],
        "H30": [_coverage_run("H30", {0.3: 1, 0.5: 6}, 3), _coverage_run("H30", {0.3: 1, 0.5: 8}, 4)],
        "H15": [_coverage_run("H15", {0.3: 3, 0.5: 2}, 5), _coverage_run("H15", {0.3: 2}, 6)],
    }
    effects = {(e.condition, e.level): e for e in milestone_effects("sine", groups, load_paper(), levels=(0.3, 0.5))}
    later = effects[("H30", 0.5)]
    assert (later.baseline_mean, later.condition_mean, later.difference, later.symbol) == (3.5, 7.0, 3.5, "+")
    assert later.p_value == pytest.approx(mannwhitneyu([6, 8], [3, 4], alternative="two-sided").pvalue)
    assert not later.significant and later.p_value == pytest.approx(smallest_p_value(2, 2)) == pytest.approx(1 / 3)
    assert (later.paper_baseline, later.paper_condition, later.agrees_with_paper) == (15.5, 34.1, True)
    assert later.sentence().startswith("H30 reaches 50% later than H0 in the Sine (+3.5 iterations, p = 0.33)")
    assert later.sentence().endswith("as in the paper (H0 15.5, H30 34.1)")
    earlier = effects[("H30", 0.3)]
    assert earlier.symbol == "-" and earlier.agrees_with_paper is False  # paper: H0 6.9, H30 11.1
    assert "H30 reaches 30% earlier than H0 in the Sine" in earlier.sentence()
    assert "unlike the paper" in earlier.sentence()
    partial = effects[("H15", 0.5)]  # one H15 run never reached 50%: its mean is over the other, and it says so
    assert (partial.condition_reached, partial.condition_runs, partial.condition_mean) == (1, 2, 2.0)
    assert "1 of 2 H15 runs did not reach it" in partial.sentence()
    assert math.isnan(partial.p_value) and "too few runs for a test" in partial.sentence()
    assert smallest_p_value(10, 10) < 0.05 < smallest_p_value(3, 3)

    rows = {(r.condition, r.iteration): r for r in early_fitness("sine", groups)}
    assert set(rows) == {(c, i) for c in groups for i in (0, 2)}  # the initial population and a quarter of 10
    assert rows[("H30", 2)].mean_fitness == pytest.approx(0.2) and rows[("H30", 0)].best_fitness == 1.0
    assert math.isnan(rows[("H0", 0)].p_mean_vs_baseline) and rows[("H30", 0)].p_mean_vs_baseline == 1.0


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.slow
def test_report_compares_each_seeded_condition_with_h0_from_the_run_folders(report):
    import json

    from scipy.stats import mannwhitneyu

    _, out = report
    runs = out.parent / "runs"
    effects = _rows(out / "tables" / "ground-seeding-effect.csv")
    assert [(r["condition"], r["level"]) for r in effects] == [
        (c, f"{level}%") for c in ("H2", "H4") for level in (30, 40, 50, 60, 70, 80, 90)]

    def reached(condition: str, level: float) -> list[float]:
        found = []
        for rep in ("rep-01", "rep-02"):
            rows = _rows(runs / "ground" / condition / rep / "metrics.csv")
            hits = [float(r["iteration"]) for r in rows if float(r["coverage"]) >= level - 1e-12]
            found += hits[:1]
        return found

    for row in effects:
        level = int(row["level"][:-1]) / 100
        h0, mine = reached("H0", level), reached(row["condition"], level)
        assert (int(row["baseline_reached"]), int(row["condition_reached"])) == (len(h0), len(mine))
        if h0 and mine:
            assert float(row["difference"]) == pytest.approx(np.mean(mine) - np.mean(h0))
        if min(len(h0), len(mine)) >= 2:
            assert float(row["p_value"]) == pytest.approx(mannwhitneyu(mine, h0, alternative="two-sided").pvalue)
        else:  # one run against one, or none: no test
            assert math.isnan(float(row["p_value"])) and row["significant"] == "False"
        assert row["paper_condition"] == row["agrees_with_paper"] == ""  # the paper ran no H2 or H4
        assert float(row["paper_baseline"]) == {"30%": 7.0, "50%": 15.4}.get(row["level"], float(row["paper_baseline"]))
    seeds = {r["condition"]: r for r in _rows(out / "tables" / "ground-seeds.csv")}
    for condition, humans in (("H2", 2), ("H4", 4)):
        population = json.loads((runs / "ground" / condition / "rep-01" / "seeds.json").read_text())["population"]
        lineage = _rows(runs / "ground" / condition / "rep-01" / "lineage.csv")[:humans]
        assert [p["origin"] for p in population[:humans]] == ["human"] * humans
        row = seeds[condition]
        assert int(row["seeds"]) == int(row["distinct_genomes"]) == humans
        assert int(row["participants"]) == len({p["participant"] for p in population[:humans]})
        assert int(row["cells"]) == len({r["cell"] for r in lineage})
        assert float(row["seed_mean_fitness"]) == pytest.approx(np.mean([float(r["fitness"]) for r in lineage]))
        randoms = [float(r["fitness"]) for rep in ("rep-01", "rep-02")
                   for r in _rows(runs / "ground" / "H0" / rep / "lineage.csv")
                   if r["iteration"] == "0"]
        assert int(row["random_designs"]) == 12 and float(row["random_best_fitness"]) == max(randoms)
    text = (out / "report.md").read_text()
    assert "## Human seeds against H0, all environments" in text and "### Human seeds against H0" in text
    assert "H2 reaches 50%" in text or "cannot be compared at 50%" in text
