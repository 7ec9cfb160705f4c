"""The process pool's schedules: every one gives the serial evaluator's results, in the batch's order."""

from __future__ import annotations

import math
from dataclasses import astuple
from pathlib import Path

import numpy as np
import pytest

from evorobogami.evolution.errors import EvolutionError
from evorobogami.evolution.evaluation import (
    SCHEDULES,
    Evaluation,
    ProcessPoolEvaluator,
    SerialEvaluator,
    expected_cost,
)
from evorobogami.evolution.operators import random_genomes
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import ARCHIVE_FILE, METRIC_COLUMNS, RunFolder
from evorobogami.sim.design import design_from_genome, design_to_genome, neutral_design
from evorobogami.sim.summary import EndReason

TIMINGS = ("wall_seconds", "cpu_seconds", "busy_seconds")


def _outcome(evaluation: Evaluation) -> tuple:
    """Everything but the timings, NaN made comparable."""
    values = dict(zip(Evaluation.__dataclass_fields__, astuple(evaluation), strict=True))
    return tuple(repr(value) for name, value in values.items() if name not in TIMINGS)


@pytest.fixture(scope="module")
def batch() -> np.ndarray:
    genomes = random_genomes(9, np.random.default_rng(3))
    costs = [expected_cost(genome) for genome in genomes]
    # the longest-first order must differ from the batch's, or putting the results back would go untested
    assert sorted(range(len(costs)), key=lambda i: -costs[i]) != list(range(len(costs)))
    return genomes


def test_expected_cost_is_the_number_of_leg_links():
    neutral = neutral_design()
    assert expected_cost(design_to_genome(neutral)) == sum(leg.num_links for leg in neutral.legs) > 0
    for genome in random_genomes(5, np.random.default_rng(0)):
        assert expected_cost(genome) == sum(leg.num_links for leg in design_from_genome(genome).legs)


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_each_schedule_returns_the_serial_results_in_the_batch_order(batch: np.ndarray, schedule):
    serial = SerialEvaluator().evaluate(batch, "ground", 0.5)
    with ProcessPoolEvaluator(2, schedule=schedule) as pool:
        pooled = pool.evaluate(batch, "ground", 0.5)
        assert pool.evaluate(batch[:0], "ground", 0.5) == []
    assert [_outcome(e) for e in pooled] == [_outcome(e) for e in serial]
    assert len({_outcome(e) for e in pooled}) == len(batch)  # distinct robots: a swap would show
    for evaluation in pooled:  # busy time is measured around the whole evaluation, the simulation inside it
        assert evaluation.busy_seconds >= evaluation.wall_seconds > 0


def test_an_unknown_schedule_is_one_clear_error():
    with pytest.raises(EvolutionError, match="schedule must be one of longest-first, in-order, got 'chunks'"):
        ProcessPoolEvaluator(1, schedule="chunks")  # type: ignore[arg-type]  # only bench/ has it now


def test_one_and_two_worker_pools_give_the_same_archive_and_metrics(tmp_path: Path):
    config = RunConfig(env="ground", seed=5, iterations=3, batch_size=6, initial_population=6, duration_s=0.5)
    for workers in (1, 2):
        with ProcessPoolEvaluator(workers) as pool:
            run_map_elites(config, tmp_path / str(workers), evaluator=pool)
    one, two = tmp_path / "1", tmp_path / "2"
    assert (one / ARCHIVE_FILE).read_bytes() == (two / ARCHIVE_FILE).read_bytes()
    a, b = RunFolder(one).read_metrics(), RunFolder(two).read_metrics()
    assert a["num_elites"][-1] > 0
    for column in METRIC_COLUMNS:
        if column not in ("eval_seconds", "wall_seconds"):
            assert np.array_equal(a[column], b[column], equal_nan=True), column


def test_an_evaluations_flags_follow_its_reason_and_its_dict_keeps_both():
    for reason in EndReason:
        evaluation = Evaluation(fitness=0.1, features=(0.2, 0.3), dx=0.1, dy=0.0, reason=reason, wall_seconds=1.0)
        assert (evaluation.fell_off, evaluation.failed) == (reason is EndReason.FELL_OFF, reason is EndReason.UNSTABLE)
        row = evaluation.to_dict()
        # the keys and their order as the dataclass's fields gave them when the flags were stored
        assert list(row) == ["fitness", "features", "dx", "dy", "fell_off", "failed", "reason", "wall_seconds",
                             "cpu_seconds", "busy_seconds"]
        assert (row["fell_off"], row["failed"], row["reason"]) == (evaluation.fell_off, evaluation.failed, reason)
        assert row["features"] == [0.2, 0.3]
    assert Evaluation(fitness=math.nan, features=(0.0, 0.0), dx=math.nan, dy=math.nan, reason=EndReason.UNSTABLE,
                      wall_seconds=0.0).to_dict()["fitness"] is None
