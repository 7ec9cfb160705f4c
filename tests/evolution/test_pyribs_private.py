"""The private parts of pyribs' GridArchive that a checkpoint relies on, pinned: a pyribs that changes them fails here.

pyribs (0.12) can neither save nor rebuild an archive except by pickling it,
and a checkpoint is never unpickled, so ``archive_state``/``restore_archive``
(evolution/archive.py) read and set four private parts, one test each:

- ``_objective_sum``: the running sum of objectives its QD-score and mean come from;
- ``_rng``: the generator ``sample_elites`` draws from;
- ``_store.add(indices, data)``: puts elites into the store in a given order;
- ``_stats_update(new_objective_sum, new_best_index)``: recomputes the statistics.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
from pins import checked_against
from ribs.archives import ArrayStore

from evorobogami.evolution.archive import archive_state, insert, make_archive, restore_archive
from evorobogami.evolution.evaluation import Evaluation
from evorobogami.sim.design import GENOME_LENGTH
from evorobogami.sim.summary import EndReason


def _filled(count: int = 12):
    archive = make_archive()
    rng = np.random.default_rng(5)
    evaluations = [
        Evaluation(fitness=float(rng.normal()), features=(float(rng.random()), float(rng.random())), dx=0.0, dy=0.0,
                   reason=EndReason.COMPLETED, wall_seconds=0.0)
        for _ in range(count)
    ]
    insert(archive, rng.random((count, GENOME_LENGTH)), evaluations, iteration=1)
    return archive


def test_objective_sum_is_the_running_sum_of_the_stored_objectives() -> None:
    checked_against("ribs", "0.12.0")
    assert float(make_archive()._objective_sum) == 0.0
    archive = _filled()
    assert math.isclose(float(archive._objective_sum), float(np.sum(archive.data("objective"))))
    assert math.isclose(float(archive.stats.qd_score),
                        float(archive._objective_sum) - len(archive) * archive.qd_score_offset)


def test_rng_is_the_generator_sample_elites_draws_from() -> None:
    checked_against("ribs", "0.12.0")
    archive = _filled()
    assert isinstance(archive._rng, np.random.Generator)
    state = archive._rng.bit_generator.state
    first = archive.sample_elites(5)["index"]
    archive._rng.bit_generator.state = state
    assert np.array_equal(archive.sample_elites(5)["index"], first)


def test_store_add_places_elites_in_the_order_given() -> None:
    checked_against("ribs", "0.12.0")
    archive = make_archive()
    assert isinstance(archive._store, ArrayStore)
    assert list(inspect.signature(archive._store.add).parameters) == ["indices", "data"]
    source = _filled()
    data = source.data()
    fields = {name: values[::-1] for name, values in data.items() if name != "index"}
    for row, cell in enumerate(data["index"][::-1]):
        archive._store.add([cell], {name: values[row:row + 1] for name, values in fields.items()})
    assert np.array_equal(archive.data("index"), data["index"][::-1])  # pyribs' storage order is the order added


def test_stats_update_takes_the_sum_and_a_best_index_and_recomputes_the_statistics() -> None:
    checked_against("ribs", "0.12.0")
    assert list(inspect.signature(make_archive()._stats_update).parameters) == ["new_objective_sum", "new_best_index"]
    source = _filled()
    fields, arrays = archive_state(source)
    restored = restore_archive(fields, arrays)  # calls _stats_update and sets _rng's state
    assert float(restored.stats.obj_max) == float(source.stats.obj_max)
    assert float(restored.stats.qd_score) == float(source.stats.qd_score)
    assert float(restored.stats.obj_mean) == float(source.stats.obj_mean)
    assert restored.stats.num_elites == source.stats.num_elites == len(source)
    assert np.array_equal(restored.sample_elites(4)["index"], source.sample_elites(4)["index"])
