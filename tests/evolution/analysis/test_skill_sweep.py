"""Effect sizes and bootstrap intervals for every comparison, and the skill-sweep section from small real runs."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from evorobogami.evolution.analysis.report import build_report
from evorobogami.evolution.analysis.runs import load_runs
from evorobogami.evolution.analysis.skill_sweep import skill_points, sweep_conditions
from evorobogami.evolution.analysis.stats import cliffs_delta, compare, comparison_table, difference_interval
from evorobogami.evolution.analysis.tables import p_value_text
from evorobogami.evolution.campaign import load_campaign, run_campaign
from evorobogami.evolution.evaluation import SerialEvaluator


def test_cliffs_delta_and_the_bootstrap_interval():
    assert cliffs_delta([6, 7, 8], [1, 2, 3]) == 1.0 and cliffs_delta([1, 2], [6, 7]) == -1.0
    assert cliffs_delta([1, 2, 3], [2]) == pytest.approx(0.0)  # one pair above, one below, one tie
    assert cliffs_delta([3, 3], [1, 3]) == pytest.approx(0.5)
    assert math.isnan(cliffs_delta([], [1.0]))
    low, high = difference_interval([20, 22, 21, 19, 25], [15, 16, 17, 14, 18, 16])
    assert low < 21.4 - 16.0 < high and (low, high) == difference_interval([20, 22, 21, 19, 25],
                                                                            [15, 16, 17, 14, 18, 16])  # seeded
    assert low > 3.0 and high < 8.0
    assert difference_interval([5.0, 5.0], [2.0, 2.0]) == (3.0, 3.0)  # nothing varies
    assert all(math.isnan(v) for v in difference_interval([1.0], [1.0, 2.0]))
    (c,) = compare({"H0": [15, 16, 17, 14, 18], "H30": [20, 22, 21, 19, 25]}, ["H0", "H30"])
    assert c.cliffs_delta == 1.0 and c.ci_low < c.difference < c.ci_high and c.significant
    table = comparison_table([c], "iterations", digits=1)
    assert "| H0 | H30 | 16.0 (n=5) | 21.4 (n=5) | **+5.4** | [" in table and "| +1.00 | 0.008 |" in table


def test_a_small_p_value_never_reads_as_zero():
    assert [p_value_text(p) for p in (0.5, 0.1, 0.0476, 0.0079, 0.001, 0.00046, 1.08e-5)] == [
        "0.50", "0.10", "0.048", "0.008", "0.001", "0.00046", "1.1e-05"]
    assert p_value_text(math.nan) == "n/a" and p_value_text(None) == "n/a"


SWEEP = """
name = "sweep"
designs = "designs.json"
environments = ["sine"]
conditions = ["H0", "H2",
    {name = "H2-novice", humans = 2, designs = "novice.json"},
    {name = "H2-expert", humans = 2, designs = "expert.json"}]
repeats = 2
seed = 3
iterations = 4
batch_size = 4
initial_population = 6
duration_s = 0.5
workers = 1
"""


def test_sweep_conditions_are_found_by_name_in_skill_order():
    assert sweep_conditions(["H0", "H30", "H30-expert", "H30-novice", "H30-intermediate"]) == [
        ("H30", "other"), ("H30-novice", "novice"), ("H30-intermediate", "intermediate"), ("H30-expert", "expert")]
    assert sweep_conditions(["H0", "H30", "H30-expert"]) == []  # one skill is no sweep
    assert sweep_conditions(["H0", "H15", "H30"]) == []


@pytest.mark.slow
def test_the_skill_sweep_section_from_small_real_runs(tmp_path: Path, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    write_dataset(tmp_path / "novice.json", participants=2)
    write_dataset(tmp_path / "expert.json", participants=4, versions=3)
    config = load_campaign(write_config(tmp_path, SWEEP))
    run_campaign(config, tmp_path / "runs", evaluator=SerialEvaluator(), progress=False)
    groups = load_runs(tmp_path / "runs").by_condition("sine")
    points = skill_points("sine", groups)
    assert [p.condition for p in points][::5] == ["H2", "H2-novice", "H2-expert"]
    assert [p.measure for p in points[:5]] == ["coverage 30%", "coverage 50%", "coverage 70%", "mean fitness at 1",
                                              "best fitness at 4"]
    for point in points:
        if point.measure.startswith("best"):  # the best fitness after the 4 iterations, from metrics.csv itself
            h0 = [float(r.metrics["best_fitness"][4]) for r in groups["H0"]]
            mine = [float(r.metrics["best_fitness"][4]) for r in groups[point.condition]]
            assert point.difference == pytest.approx(np.mean(mine) - np.mean(h0))
            assert point.cliffs_delta == pytest.approx(cliffs_delta(mine, h0))
            assert (point.ci_low, point.ci_high) == pytest.approx(difference_interval(mine, h0), nan_ok=True)
        assert math.isfinite(point.seed_mean_fitness)  # from the runs' lineage
    report = build_report(tmp_path / "runs", tmp_path / "report", gifs=False)
    text = (tmp_path / "report" / "report.md").read_text()
    assert "### Seeds of several skills" in text and "(figures/sine-skill-sweep.png)" in text
    assert "95% bootstrap interval" in text and "Cliff's delta" in text
    figure = tmp_path / "report" / "figures" / "sine-skill-sweep.png"
    assert figure in report.files
    with Image.open(figure) as image:
        assert image.format == "PNG" and image.width > 800
    with open(tmp_path / "report" / "tables" / "sine-skill-sweep.csv", newline="") as handle:
        assert len(list(csv.DictReader(handle))) == len(points) == 15
