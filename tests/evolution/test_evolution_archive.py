"""The pyribs archive with the paper's insertion rules, and its metrics against hand computation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from evorobogami.evolution.archive import (
    ARCHIVE_DIMS,
    QD_SCORE_OFFSET_M,
    archive_metrics,
    archive_to_json,
    cell_of,
    elite_mean,
    fitness_grid,
    insert,
    make_archive,
    read_final_archive,
)
from evorobogami.evolution.evaluation import Evaluation
from evorobogami.sim.design import GENOME_LENGTH, design_from_dict, design_from_genome
from evorobogami.sim.summary import EndReason


def _evaluation(fitness: float, features: tuple[float, float], failed: bool = False) -> Evaluation:
    reason = EndReason.UNSTABLE if failed else EndReason.COMPLETED
    return Evaluation(fitness=math.nan if failed else fitness, features=features, dx=fitness, dy=0.0,
                      reason=reason, wall_seconds=0.0)


def _genomes(count: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((count, GENOME_LENGTH))


def _cells(archive) -> dict[tuple[int, int], float]:
    data = archive.data()
    return {cell_of(i): float(f) for i, f in zip(data["index"], data["objective"], strict=True)}


def test_insertion_rules_empty_better_worse_and_same_batch():
    archive = make_archive()
    cell_a, cell_b = (0.01, 0.01), (0.99, 0.51)  # cells (0, 0) and (19, 10)
    genomes = _genomes(3)
    first = insert(archive, genomes, [_evaluation(0.1, cell_a), _evaluation(-0.3, cell_b), _evaluation(0.5, cell_a)], 0)
    # Two children in one empty cell: only the fitter is kept.
    assert _cells(archive) == {(0, 0): 0.5, (19, 10): -0.3}
    assert first.new_cells == 2 and first.improved == 0
    kept = archive.retrieve_single(np.array(cell_a))[1]
    assert np.array_equal(kept["solution"], genomes[2])

    # A worse child does not replace; a better one does; an equal one does not.
    insert(archive, _genomes(1, 1), [_evaluation(0.4, cell_a)], 1)
    assert _cells(archive)[(0, 0)] == 0.5
    insert(archive, _genomes(1, 2), [_evaluation(0.5, cell_a)], 2)
    assert archive.retrieve_single(np.array(cell_a))[1]["iteration"] == 0
    better = insert(archive, _genomes(1, 3), [_evaluation(-0.2, cell_b)], 3)
    assert better.improved == 1 and _cells(archive)[(19, 10)] == -0.2
    assert archive.retrieve_single(np.array(cell_b))[1]["iteration"] == 3


def test_failed_evaluations_are_discarded_and_counted():
    archive = make_archive()
    result = insert(archive, _genomes(2), [_evaluation(0.0, (0.5, 0.5), failed=True), _evaluation(0.2, (0.5, 0.5))], 0)
    assert result.failed == 1 and len(archive) == 1
    result = insert(archive, _genomes(1), [_evaluation(0.0, (0.1, 0.1), failed=True)], 1)
    assert result.failed == 1 and len(archive) == 1


def test_features_at_the_bounds_land_in_the_edge_cells():
    archive = make_archive()
    insert(archive, _genomes(2), [_evaluation(0.1, (0.0, 1.0)), _evaluation(0.2, (1.0, 0.0))], 0)
    assert set(_cells(archive)) == {(0, ARCHIVE_DIMS[1] - 1), (ARCHIVE_DIMS[0] - 1, 0)}


def test_metrics_against_a_hand_computed_archive():
    archive = make_archive()
    fitnesses = [0.5, -0.25, 0.125, 1.0, 0.0, -1.5, 0.75, 0.25, 0.375, 2.0, -0.5]
    features = [((i + 0.5) / 20, ((3 * i) % 20 + 0.5) / 20) for i in range(len(fitnesses))]
    insert(archive, _genomes(len(fitnesses)), [_evaluation(f, x) for f, x in zip(fitnesses, features, strict=True)], 0)
    metrics = archive_metrics(archive)
    n = len(fitnesses)
    assert metrics.num_elites == n
    assert metrics.coverage == n / 400
    assert metrics.qd_score == pytest.approx(sum(f - QD_SCORE_OFFSET_M for f in fitnesses))
    assert metrics.mean_fitness == pytest.approx(sum(fitnesses) / n)
    assert metrics.best_fitness == 2.0
    # Top 10% of 11 elites, rounded up: the best 2.
    assert metrics.elite_mean_fitness == pytest.approx((2.0 + 1.0) / 2)


def test_metrics_of_an_empty_archive_and_elite_mean_edges():
    metrics = archive_metrics(make_archive())
    assert metrics.num_elites == 0 and metrics.coverage == 0 and metrics.qd_score == 0
    assert math.isnan(metrics.mean_fitness) and math.isnan(metrics.best_fitness)
    assert elite_mean(np.array([3.0])) == 3.0
    assert elite_mean(np.arange(20.0)) == pytest.approx((19 + 18) / 2)


def test_archive_json_keeps_every_elite_with_its_design():
    archive = make_archive()
    genomes = _genomes(3, 5)
    insert(archive, genomes, [_evaluation(0.1 * k, ((k + 0.5) / 20, 0.3)) for k in range(3)], 4)
    document = archive_to_json(archive, env="ground", iteration=4)
    assert document["env"] == "ground" and len(document["elites"]) == 3
    assert [e["index"] for e in document["elites"]] == sorted(e["index"] for e in document["elites"])
    for elite in document["elites"]:
        genome = np.array(elite["genome"])
        assert design_from_dict(elite["design"]) == design_from_genome(genome)
        assert any(np.array_equal(genome, g) for g in genomes)
    final = read_final_archive(json.loads(json.dumps(document)))  # as the analysis reads archive.json
    assert final.iteration == 4 and [e.genome for e in final.elites] == [tuple(e["genome"]) for e in document["elites"]]
    assert all(design_from_dict(e.design) == design_from_genome(np.array(e.genome)) for e in final.elites)
    grid = fitness_grid(final)
    assert np.isfinite(grid).sum() == 3 and grid[2, 6] == pytest.approx(0.2)
