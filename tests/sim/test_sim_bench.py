"""The workload benchmark's design set is what an H0 run evaluates first (no timing is tested)."""

import numpy as np

from evorobogami.evolution.seeding import initial_population
from evorobogami.sim.bench import OLD_TERRAINS, workload_designs
from evorobogami.sim.design import design_from_genome, neutral_design
from evorobogami.sim.environments import TASK_ENVIRONMENTS, load_environment


def test_the_workload_is_the_neutral_robot_and_an_h0_runs_initial_population():
    designs = workload_designs(count=4, seed=1)
    genomes, origins = initial_population([], 4, np.random.default_rng(1))
    assert designs[0] == neutral_design()
    assert designs[1:] == [design_from_genome(genome) for genome in genomes]
    assert {origin.origin for origin in origins} == {"random"}


def test_every_task_environment_has_an_old_terrain_to_compare_with():
    assert set(OLD_TERRAINS) == set(TASK_ENVIRONMENTS)
    for new, old in OLD_TERRAINS.items():
        assert load_environment(old).title.split(" ")[0] == load_environment(new).title
