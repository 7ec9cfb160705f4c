"""Variation operators: every child is a valid genome, and the draws are reproducible and private."""

from __future__ import annotations

import random

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from evorobogami.evolution.operators import VariationParams, make_children, random_genomes, select_parents, vary
from evorobogami.sim.design import GENOME_LENGTH, design_from_genome

genes = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
# Edge genes (exactly 0, exactly 1, equal parents) are where bounded SBX divides by gaps.
edge_genes = st.sampled_from([0.0, 1.0, 0.5, 1e-15, 1 - 1e-15])
genome = arrays(np.float64, GENOME_LENGTH, elements=st.one_of(genes, edge_genes))


def _valid(children: np.ndarray) -> None:
    assert children.shape[1] == GENOME_LENGTH
    assert np.all(np.isfinite(children))
    assert children.min() >= 0.0 and children.max() <= 1.0
    for child in children:
        design = design_from_genome(child)
        assert 2 <= design.num_legs <= 6
        assert all(2 <= leg.num_links <= 3 for leg in design.legs)


@settings(max_examples=150, deadline=None)
@given(first=genome, second=genome, seed=st.integers(0, 2**32 - 1),
       crossover=st.floats(0.0, 1.0), mutation=st.floats(0.0, 1.0))
def test_vary_always_gives_valid_genomes(first, second, seed, crossover, mutation):
    params = VariationParams(crossover_probability=crossover, mutation_probability=mutation)
    children = vary(np.stack([first, second]), np.random.default_rng(seed), params)
    _valid(children)


def test_identical_parents_still_vary_only_through_mutation():
    parents = np.full((2, GENOME_LENGTH), 0.3)
    children = vary(parents, np.random.default_rng(1), VariationParams(mutation_probability=0.0))
    assert np.array_equal(children, parents)


def test_same_seed_same_children_and_the_global_random_is_left_alone():
    parents = random_genomes(30, np.random.default_rng(0))
    random.seed(123)
    expected_global = random.random()
    random.seed(123)
    first = make_children(parents, 30, np.random.default_rng(7))
    assert random.random() == expected_global  # DEAP ran on a private state
    random.seed(999)  # whatever the global state, the children depend on the run's generator only
    second = make_children(parents, 30, np.random.default_rng(7))
    assert np.array_equal(first, second)
    assert not np.array_equal(first, make_children(parents, 30, np.random.default_rng(8)))


def test_children_differ_from_parents_at_the_paper_rates():
    parents = random_genomes(200, np.random.default_rng(3))
    children = vary(parents, np.random.default_rng(4))
    changed = np.mean(children != parents)
    # SBX touches about half the genes of 75% of pairs, mutation 10% of genes: most genes change.
    assert 0.3 < changed < 0.6


def test_odd_batch_and_uniform_parent_selection():
    solutions = np.arange(5 * GENOME_LENGTH, dtype=float).reshape(5, GENOME_LENGTH) / (5 * GENOME_LENGTH)
    assert make_children(solutions, 7, np.random.default_rng(0)).shape == (7, GENOME_LENGTH)
    picks = select_parents(solutions, 5000, np.random.default_rng(0))
    counts = np.bincount([int(np.argmax(np.all(solutions == row, axis=1))) for row in picks], minlength=5)
    assert counts.min() > 900 and counts.max() < 1100
