"""The paper's published figures: the shipped data file, the comparison cells and the report's section."""

from __future__ import annotations

import math

import pytest
from PIL import Image

from evorobogami.evolution.analysis.paper import (
    RunSettings,
    beside,
    load_paper,
    parse_paper,
    setting_differences,
)
from evorobogami.evolution.analysis.report import build_report
from evorobogami.evolution.campaign import load_campaign, run_campaign
from evorobogami.evolution.errors import AnalysisError
from evorobogami.evolution.evaluation import SerialEvaluator


def test_the_shipped_figures_are_the_papers_tables_in_metres():
    paper = load_paper()
    assert paper.doi == "10.1145/3512290.3528867" and paper.fitness_to_metres == 0.1
    assert paper.milestone("coverage", "ground", "H0", 0.5) == 15.4
    assert paper.milestone("coverage", "valley", "H30", 0.9) == 139.9
    assert paper.milestone("fitness", "ground", "H25", 0.6) == 358.8
    assert paper.milestone("coverage", "ground", "H2", 0.5) is None
    assert paper.table3_value("ground", "mean", "H0_initial") == pytest.approx(-0.064)
    assert paper.table3_value("valley", "best", "H0_final") == pytest.approx(1.345)
    assert paper.table3_value("sine", "mean", "human_over_h0_final") == 103.45  # a percentage, not converted
    assert paper.unique_designs == {"ground": 125, "sine": 128, "valley": 130}
    assert paper.collected_per_environment == 143
    assert (paper.settings.iterations, paper.settings.repeats, paper.settings.simulated_seconds) == (2000, 10, 30.0)
    for kind in ("coverage", "fitness"):
        for env in ("ground", "sine", "valley"):
            assert sorted(paper.milestones[kind][env]) == sorted(paper.settings.conditions)
            for reached in paper.milestones[kind][env].values():
                assert list(reached.values()) == sorted(reached.values())  # a later level is never reached earlier


def test_a_damaged_figures_file_is_an_analysis_error():
    with pytest.raises(AnalysisError, match="not a version 1"):
        parse_paper({"format": "something else"})
    with pytest.raises(AnalysisError, match="missing or malformed"):
        parse_paper({"format": "evorobogami-paper-figures", "format_version": 1})


def test_cells_show_the_measured_value_the_papers_and_the_ratio():
    assert beside(14.0, 15.4) == "14.0 (paper 15.4, x0.91)"
    assert beside(math.nan, 15.4) == "n/a (paper 15.4)"
    assert beside(0.204, None, digits=3) == "0.204"


def test_settings_that_differ_from_the_papers_are_named():
    paper = load_paper()
    same = [RunSettings(2000, 30, 30, 30.0)] * 10
    assert setting_differences(paper, same, {"H0": 10}) == []
    short = [RunSettings(100, 30, 30, 15.0)] * 3
    differences = setting_differences(paper, short, {"H0": 3})
    assert differences == ["iterations 100 (paper 2000)", "simulated seconds 15 (paper 30)",
                           "repeats per condition 3 (paper 10)"]


CAMPAIGN = """
name = "tiny-paper"
designs = "designs.json"
environments = ["ground"]
conditions = ["H0", {name = "H2", humans = 2}]
repeats = 1
seed = 5
iterations = 2
batch_size = 4
initial_population = 6
duration_s = 0.3
"""


@pytest.mark.slow
def test_the_report_puts_the_paper_beside_matching_conditions_only(tmp_path, write_dataset, write_config):
    write_dataset(tmp_path / "designs.json")
    config = load_campaign(write_config(tmp_path, CAMPAIGN))
    run_campaign(config, tmp_path / "runs", evaluator=SerialEvaluator(), progress=False)
    result = build_report(tmp_path / "runs", tmp_path / "report", gifs=False)
    text = (tmp_path / "report" / "report.md").read_text()
    assert "### Beside the paper" in text and "doi:10.1145/3512290.3528867" in text
    assert "**Settings differ from the paper's**" in text
    assert "iterations 2 (paper 2000)" in text and "simulated seconds 0.3 (paper 30)" in text
    coverage_table = text.split("### Iterations to reach a coverage")[1].split("###")[0]
    h0_row_30 = next(line for line in coverage_table.splitlines() if line.startswith("| 30%"))
    cells = [cell.strip() for cell in h0_row_30.strip("|").split("|")]
    assert "(paper 7.0" in cells[1]  # H0: the paper ran it
    assert "paper" not in cells[2]  # H2: the paper did not
    section = text.split("### Beside the paper")[1].split("\n### ")[0]
    table3 = next(line for line in section.splitlines() if line.startswith("| H0 |"))
    assert "(paper -0.064" in table3 and "(paper 0.308" in table3 and "(paper 0.650" in table3
    figure = tmp_path / "report" / "figures" / "ground-coverage-vs-paper.png"
    assert figure in result.files and "(figures/ground-coverage-vs-paper.png)" in text
    with Image.open(figure) as image:
        assert image.format == "PNG" and image.width > 400
