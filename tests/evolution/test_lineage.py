"""Lineage: ids, parents and operators of every evaluated design, the human-ancestry share, resume, the report."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from evorobogami import data_file
from evorobogami.evolution.analysis.lineage_report import ancestors, elites_over_iterations, read_lineage, share_curve
from evorobogami.evolution.analysis.report import build_report
from evorobogami.evolution.archive import insert, make_archive
from evorobogami.evolution.evaluation import Evaluation, SerialEvaluator
from evorobogami.evolution.lineage import LINEAGE_FILE, Lineage, sbx_weights
from evorobogami.evolution.operators import VariationTrace, make_children
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import ARCHIVE_FILE, SEEDS_FILE
from evorobogami.evolution.seeding import SeedOrigin
from evorobogami.sim.design import GENOME_LENGTH, allele_paths, design_from_genome
from evorobogami.sim.summary import EndReason

DESIGNS = data_file("experiments", "synthetic-designs.json")
SMALL = {"env": "ground", "seed": 5, "batch_size": 6, "initial_population": 6, "humans": 3, "duration_s": 0.5}


def _config(**changes: object) -> RunConfig:
    return RunConfig(**{**SMALL, "designs": str(DESIGNS), "iterations": 5, **changes})  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lineage") / "run"
    run_map_elites(_config(), out)
    return out


def test_sbx_weights() -> None:
    a, b = np.array([0.2, 0.2, 0.4, 0.5]), np.array([0.6, 0.2, 0.8, 0.9])
    child = np.array([0.2, 0.2, 0.7, 1.0])  # a's value, a = b, a quarter of the way from b, beyond b
    assert np.allclose(sbx_weights(child, a, b), [1.0, 0.5, 0.25, 0.1 / 0.6])


def _evaluation(fitness: float, features: tuple[float, float]) -> Evaluation:
    """An evaluation result as a back-end returns it (the bookkeeping under test does not simulate)."""
    return Evaluation(fitness=fitness, features=features, dx=fitness, dy=0.0,
                      reason=EndReason.COMPLETED, wall_seconds=0.0, cpu_seconds=0.0)


def test_shares_follow_crossover_weights_and_replaced_elites_are_dropped(tmp_path: Path) -> None:
    lineage = Lineage(tmp_path)
    archive = make_archive()
    genomes = np.vstack([np.full(GENOME_LENGTH, 0.2), np.full(GENOME_LENGTH, 0.8)])
    batch = lineage.initial(genomes, [SeedOrigin(origin="human", participant="P1", version="3"),
                                          SeedOrigin(origin="random")])
    evaluations = [_evaluation(0.1, (0.1, 0.1)), _evaluation(0.2, (0.9, 0.9))]
    insert(archive, genomes, evaluations, 0)
    lineage.settle(batch, archive, genomes, evaluations, 0)
    assert sorted(lineage.state.cell_elite.values()) == [0, 1]
    # One crossed pair of (human, random): child 0 a quarter of the way from the human's genes to the random's.
    after = np.vstack([np.full(GENOME_LENGTH, 0.35), np.full(GENOME_LENGTH, 0.8)])
    # Parent rows index the elites in cell order: the human's cell (features 0.1, 0.1) comes first.
    trace = VariationTrace(parent_rows=np.array([0, 1]), crossed=np.array([True]), after_crossover=after)
    children = after.copy()
    children[1, 0] = 0.81  # child 1 also mutated
    child_batch = lineage.children(archive, trace, children)
    assert list(child_batch.ids) == [2, 3]
    assert child_batch.parents == [(0, 1), (1, 0)]
    assert child_batch.operators == ["crossover", "both"]
    assert np.allclose(child_batch.shares[0], 0.75) and np.allclose(child_batch.shares[1], 0.0)
    assert list(child_batch.human_ancestor) == [True, True]
    # Child 2 beats the human seed in its cell; child 3 lands elsewhere.
    evaluations = [_evaluation(0.5, (0.1, 0.1)), _evaluation(0.3, (0.5, 0.5))]
    insert(archive, children, evaluations, 1)
    lineage.settle(child_batch, archive, children, evaluations, 1)
    assert sorted(lineage.state.cell_elite.values()) == [1, 2, 3]
    assert set(lineage.state.shares) == {1, 2, 3}  # the replaced human seed is no longer a possible parent
    rows = read_lineage(tmp_path)
    assert [(r.id, r.entered, r.operator) for r in rows] == [(0, True, "human"), (1, True, "random"),
                                                             (2, True, "crossover"), (3, True, "both")]
    assert rows[0].origin == "P1:3" and rows[2].human_share == pytest.approx(0.75)


def test_every_evaluated_design_has_a_row_with_consistent_parents(reference: Path) -> None:
    rows = read_lineage(reference)
    assert rows is not None
    config = _config()
    assert [r.id for r in rows] == list(range(6 + 5 * 6))
    seeds = json.loads((reference / SEEDS_FILE).read_text())["population"]
    for row, seed in zip(rows[:6], seeds, strict=True):
        assert row.operator == seed["origin"] and row.parents == ()
        if seed["origin"] == "human":
            assert row.origin == f"{seed['participant']}:{seed['version']}"
            assert (row.human_share, row.human_ancestor) == (1.0, True)
        else:
            assert (row.origin, row.human_share, row.human_ancestor) == ("random", 0.0, False)
    states = elites_over_iterations(rows)
    assert len(states) == config.iterations + 1
    by_id = {r.id: r for r in rows}
    for row in rows[6:]:
        expected = ("crossover", "both") if len(row.parents) == 2 else ("mutation", "copy")
        assert row.operator in expected and len(row.parents) in (1, 2)
        # Every parent was an elite of the archive the child was bred from.
        alive = {e.id for e in states[row.iteration - 1].values()}
        assert set(row.parents) <= alive
        assert row.human_ancestor == any(by_id[p].human_ancestor for p in row.parents)
        assert 0.0 <= row.human_share <= 1.0
        if row.operator == "copy":
            assert row.human_share == by_id[row.parents[0]].human_share
    # The replayed final archive is the archive the run wrote.
    archive = json.loads((reference / ARCHIVE_FILE).read_text())
    final = states[-1]
    assert {e["index"]: e["fitness"] for e in archive["elites"]} == {cell: r.fitness for cell, r in final.items()}
    curve = share_curve(rows)
    assert curve[0] == pytest.approx(np.mean([r.human_share for r in states[0].values()]))
    tree = ancestors(rows, max(final.values(), key=lambda r: r.fitness).id)
    assert tree[0][1] == 0 and all(r.operator in ("human", "random") for r, _d in tree if not r.parents)


def test_a_share_is_a_mean_over_the_used_genes(reference: Path) -> None:
    rows = read_lineage(reference)
    archive = json.loads((reference / ARCHIVE_FILE).read_text())
    final = elites_over_iterations(rows)[-1]
    for elite in archive["elites"]:
        used = len(allele_paths(design_from_genome(np.array(elite["genome"]))))
        assert 6 < used <= 48
        assert 0.0 <= final[elite["index"]].human_share <= 1.0


class _Interrupting(SerialEvaluator):
    def __init__(self, calls_before: int) -> None:
        super().__init__()
        self.calls_left = calls_before

    def evaluate(self, genomes, env, duration_s):  # type: ignore[no-untyped-def]
        if self.calls_left == 0:
            raise KeyboardInterrupt
        self.calls_left -= 1
        return super().evaluate(genomes, env, duration_s)


@pytest.mark.slow
def test_interrupted_and_resumed_lineage_is_the_same_bytes(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        run_map_elites(_config(), out, evaluator=_Interrupting(3))
    with open(out / LINEAGE_FILE, "ab") as handle:
        handle.write(b"999,9,1;2,both,,0.1,5,1")  # a row of the iteration in flight, cut short by the kill
    run_map_elites(_config(), out, resume=True)
    assert (out / LINEAGE_FILE).read_bytes() == (reference / LINEAGE_FILE).read_bytes()
    assert (out / ARCHIVE_FILE).read_bytes() == (reference / ARCHIVE_FILE).read_bytes()


def test_tracing_does_not_change_the_children() -> None:
    solutions = np.random.default_rng(0).random((7, GENOME_LENGTH))
    plain = make_children(solutions, 9, np.random.default_rng(3))
    trace = VariationTrace()
    traced = make_children(solutions, 9, np.random.default_rng(3), trace=trace)
    assert np.array_equal(plain, traced)
    assert trace.parent_rows is not None and len(trace.parent_rows) == 10 and len(trace.crossed) == 5


@pytest.mark.slow
def test_analyze_reports_the_lineage(reference: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    shutil.copytree(reference, runs / "h3")
    shutil.copytree(reference, runs / "old")
    (runs / "old" / LINEAGE_FILE).unlink()  # a run made before lineage was recorded
    report = build_report(runs, tmp_path / "report", gifs=False)
    text = report.report_path.read_text(encoding="utf-8")
    assert any("1 runs have no lineage.csv" in note for note in report.notes)
    assert "### Human genetic material (lineage)" in text and "figures/ground-lineage.png" in text
    table = (tmp_path / "report" / "tables" / "ground-lineage.csv").read_text().splitlines()
    assert table[0].startswith("condition,seed,run,elites,mean_human_share,fraction_with_human_ancestor")
    assert len(table) == 2  # the run without lineage.csv is left out
    rows = read_lineage(reference)
    final = list(elites_over_iterations(rows)[-1].values())
    values = table[1].split(",")
    assert float(values[4]) == pytest.approx(np.mean([e.human_share for e in final]))
    assert float(values[5]) == pytest.approx(np.mean([e.human_ancestor for e in final]))
    assert (tmp_path / "report" / "tables" / "ground-H3-best-ancestors.csv").is_file()
