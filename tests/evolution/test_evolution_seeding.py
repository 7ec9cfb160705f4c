"""Seed datasets (export format, the original study's bag and processed user files) and the per-participant caps."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from evorobogami.evolution.errors import RunDirectoryError, SeedDatasetError
from evorobogami.evolution.run_folder import SEEDS_FILE, RunFolder
from evorobogami.evolution.seeding import (
    HumanDesign,
    RunSeeds,
    Seed,
    default_cap,
    initial_population,
    load_designs,
    original_env_name,
    select_humans,
)
from evorobogami.sim.design import design_from_genome, design_to_dict, design_to_genome, neutral_design


def _human(participant: str, version: int, fitness: float, env: str = "ground", synthetic: bool = False):
    return HumanDesign(env=env, participant=participant, version=str(version), fitness=fitness,
                       genome=np.full(53, 0.5), synthetic=synthetic)


@pytest.mark.parametrize(("humans", "cap"), [(1, 1), (5, 1), (6, 2), (10, 2), (15, 2), (16, 3), (25, 3), (30, 3),
                                              (40, 3)])
def test_the_papers_cap_per_participant(humans, cap):
    assert default_cap(humans) == cap


def test_top_n_with_at_most_k_per_participant():
    # P1 holds the three best designs; with K=1 only its best counts, then the next people.
    pool = [_human("P1", 0, 9.0), _human("P1", 1, 8.0), _human("P1", 2, 7.0), _human("P2", 0, 6.0),
            _human("P3", 0, 5.0), _human("P3", 1, 4.5), _human("P4", 0, 1.0), _human("P2", 1, 0.5)]
    chosen = select_humans(pool, "ground", 3)
    assert [(d.participant, d.version) for d in chosen] == [("P1", "0"), ("P2", "0"), ("P3", "0")]
    chosen = select_humans(pool, "ground", 6, max_per_participant=2)
    assert [(d.participant, d.version) for d in chosen] == [
        ("P1", "0"), ("P1", "1"), ("P2", "0"), ("P3", "0"), ("P3", "1"), ("P4", "0")]
    counts = {}
    for design in select_humans(pool, "ground", 8, max_per_participant=3):
        counts[design.participant] = counts.get(design.participant, 0) + 1
    assert max(counts.values()) == 3


def test_selection_ignores_other_environments_failed_and_optionally_synthetic_designs():
    pool = [_human("P1", 0, 3.0, env="sine"), _human("P2", 0, math.nan), _human("P3", 0, 1.0),
            _human("S1", 0, 5.0, synthetic=True)]
    assert [d.participant for d in select_humans(pool, "ground", 2)] == ["S1", "P3"]
    assert [d.participant for d in select_humans(pool, "ground", 1, exclude_synthetic=True)] == ["P3"]
    with pytest.raises(SeedDatasetError, match="only 1 ground designs can be chosen with at most 1 per participant"):
        select_humans(pool, "ground", 2, exclude_synthetic=True)


def test_ties_are_broken_by_participant_then_version_whatever_the_order():
    pool = [_human("P2", 10, 1.0), _human("P1", 2, 1.0), _human("P1", 10, 1.0), _human("P2", 3, 1.0)]
    expected = [("P1", "2"), ("P1", "10"), ("P2", "3")]
    assert [(d.participant, d.version) for d in select_humans(pool, "ground", 3, 2)] == expected
    assert [(d.participant, d.version) for d in select_humans(pool[::-1], "ground", 3, 2)] == expected


def test_initial_population_puts_humans_first_and_fills_with_seeded_randoms():
    humans = [_human("P1", 0, 1.0)]
    genomes, origins = initial_population(humans, 4, np.random.default_rng(0))
    again, _ = initial_population(humans, 4, np.random.default_rng(0))
    assert genomes.shape == (4, 53) and np.array_equal(genomes, again)
    assert np.array_equal(genomes[0], humans[0].genome)
    assert [o.origin for o in origins] == ["human", "random", "random", "random"]
    with pytest.raises(SeedDatasetError, match="more than the initial population"):
        initial_population(humans * 5, 4, np.random.default_rng(0))


def test_seeds_json_is_written_and_read_back_as_it_always_was(tmp_path):
    humans = [_human("P1", 0, math.nan)]
    genomes, origins = initial_population(humans, 2, np.random.default_rng(0))
    seeds = RunSeeds(env="ground", humans=1, max_per_participant=1,
                     population=tuple(Seed(origin=o, genome=tuple(g.tolist())) for o, g in zip(origins, genomes,
                                                                                              strict=True)))
    folder = RunFolder(tmp_path / "run")
    folder.create()
    folder.write_seeds(seeds)
    document = json.loads((folder.path / SEEDS_FILE).read_text())
    assert list(document) == ["env", "humans", "max_per_participant", "population"]
    # a human's origin has its six keys (a missing fitness is null), a random one only "origin"; then the genome
    assert document["population"][0] == {"origin": "human", "participant": "P1", "version": "0", "fitness": None,
                                         "synthetic": False, "source": "", "genome": [0.5] * 53}
    assert list(document["population"][1]) == ["origin", "genome"]
    read = folder.read_seeds()
    assert read.population[1] == seeds.population[1] and read.population[0].origin.participant == "P1"
    assert math.isnan(read.population[0].origin.fitness)
    document["population"][1]["genome"][3] = "half"
    (folder.path / SEEDS_FILE).write_text(json.dumps(document))
    with pytest.raises(RunDirectoryError, match=r"not a seeds file \(field 'genome': .* is not a list of numbers\)"):
        folder.read_seeds()


def _write(path: Path, document) -> Path:
    path.write_text(json.dumps(document))
    return path


def test_export_format(tmp_path: Path):
    rng = np.random.default_rng(1)
    genome = rng.random(53)
    design = design_to_dict(design_from_genome(genome))
    path = _write(tmp_path / "designs.json", {
        "format": "evorobogami-designs", "format_version": 1,
        "environments": {"ground": [{"participant": "P01", "version": 0, "fitness": 0.08, "synthetic": False,
                                     "design": design, "genome": genome.tolist()},
                                    {"participant": "P01", "version": 1, "fitness": None, "synthetic": False,
                                     "design": design}],
                         "valley": [{"participant": "P02", "version": 3, "fitness": -0.1, "synthetic": True,
                                     "genome": genome.tolist()}]},
        "summary": {"ground": {"participants": 1}},
    })
    designs = load_designs(path)
    assert [(d.env, d.participant, d.version, d.synthetic) for d in designs] == [
        ("ground", "P01", "0", False), ("ground", "P01", "1", False), ("valley", "P02", "3", True)]
    assert math.isnan(designs[1].fitness)
    assert np.array_equal(designs[0].genome, design_to_genome(design_from_genome(genome)))
    assert design_from_genome(designs[2].genome) == design_from_genome(genome)


def _bag() -> dict:
    """A bag file laid out as the original MATLAB tool (user_input_analyzer/save_bag.m) wrote them."""
    short_gene = [0.9, 0.2, 0.4, 0.6, 0.5, 0.1, 0.5, 0.3, 0.7, 0.3, 0.7, 0.3, 0.7]  # 4 legs, first leg only: padded
    return {
        "x1": {"user_id": "100001", "env": "Sine2.obj", "ver": 7, "gene": short_gene, "fitness_reference": 9.2},
        "x2": {"user_id": "random", "env": "N/A", "ver": "1", "gene": [0.1] * 53, "fitness_reference": None},
        "x3": {"user_id": "100002", "env": "Sine2.obj", "ver": 2, "gene": [0.5] * 60, "fitness_reference": 4.0},
        "timestamp": "2021-12-01 10:00:00", "comments": "", "total_count": 3, "user_seed_count": 2,
        "format_ver": "1.0",
    }


def test_original_bag_file_pads_short_genes_and_skips_random_robots(tmp_path: Path):
    designs = load_designs(_write(tmp_path / "Bag_sine.json", _bag()))
    assert [(d.env, d.participant, d.version, d.fitness) for d in designs] == [
        ("sine", "100001", "7", 9.2), ("sine", "100002", "2", 4.0)]
    padded = designs[0].genome
    assert padded.shape == (53,) and np.all(padded[13:] == 0.5) and padded[0] == 0.9
    design = design_from_genome(padded)
    assert design.num_legs == 4 and design.legs[1].links[0].length_scale == 1.0  # padding is the neutral link
    assert np.array_equal(designs[1].genome, np.full(53, 0.5))
    assert design_from_genome(designs[1].genome) == neutral_design()


def test_original_processed_user_file_and_a_folder_of_files(tmp_path: Path):
    user = {"user_id": "100003", "env_string": "ground,Sine2.obj,Valley5.obj",
            "feature_description": ["body_length", "leg_length_std"],
            "designs": {"ground": {"0": {"gene": [0.5] * 48, "fitness": 1.5, "feature": [0.4, 0.0]},
                                   "1": {"gene": [0.6] * 48, "fitness": 2.5, "feature": [0.5, 0.0]}},
                        "Valley5.obj": {"0": {"gene": [0.5] * 48, "fitness": 0.2, "feature": [0.4, 0.0]}}}}
    _write(tmp_path / "100003.json", user)
    _write(tmp_path / "Bag_sine.json", _bag())
    designs = load_designs(tmp_path)
    assert {(d.env, d.participant) for d in designs} == {
        ("ground", "100003"), ("valley", "100003"), ("sine", "100001"), ("sine", "100002")}
    assert [d.version for d in select_humans(designs, "ground", 2, 2)] == ["1", "0"]


@pytest.mark.parametrize(("name", "ours"), [("ground", "ground"), ("Sine2.obj", "sine"), ("Valley5.obj", "valley"),
                                            ("Training.obj", "practice"), ("N/A", None)])
def test_original_environment_names(name, ours):
    assert original_env_name(name) == ours


@pytest.mark.parametrize(
    ("document", "message"),
    [
        ([1, 2], "expected a JSON object"),
        ({"format": "evorobogami-archive"}, "is not a design dataset"),
        ({"hello": 1}, "not a design dataset"),
        ({"format": "evorobogami-designs", "format_version": 2, "environments": {}}, "format_version 2"),
        ({"format": "evorobogami-designs", "format_version": 1, "environments": {"moon": []}}, "unknown environment"),
        ({"format": "evorobogami-designs", "format_version": 1,
          "environments": {"ground": [{"participant": "P1", "design": {"schema_version": 1}}]}},
         "environments.ground[0]: design field 'body_scale': missing"),
        ({"total_count": 2, "x1": {"user_id": "1", "env": "ground", "gene": [0.5] * 53}}, "x2: missing"),
        ({"total_count": 1, "x1": {"user_id": "1", "env": "ground", "gene": [0.5, 1.5]}}, "must be in [0, 1]"),
        ({"total_count": 1, "x1": {"user_id": "1", "env": "ground", "gene": "abc"}}, "non-empty list"),
        ({"total_count": 1, "x1": {"user_id": "1", "env": "moon", "gene": [0.5]}}, "unknown environment"),
        ({"total_count": "3"}, "'total_count' must be a whole number"),
        ({"user_id": "1", "designs": {"ground": {"0": {"gene": [None]}}}}, "numbers only"),
    ],
)
def test_bad_datasets_name_the_problem(tmp_path: Path, document, message):
    with pytest.raises(SeedDatasetError, match=None) as caught:
        load_designs(_write(tmp_path / "bad.json", document))
    assert message in str(caught.value) and "bad.json" in str(caught.value)


def test_unreadable_files(tmp_path: Path):
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(SeedDatasetError, match="not valid JSON"):
        load_designs(tmp_path / "broken.json")
    with pytest.raises(SeedDatasetError, match="does not exist"):
        load_designs(tmp_path / "missing.json")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SeedDatasetError, match=r"holds no \.json design files"):
        load_designs(empty)


def test_the_shipped_synthetic_cohort_is_the_papers_13_and_holds_the_shipped_scripts_designs():
    """The dataset's synthetic-01..03 designs are those the shipped replay scripts build, step by step."""
    from evorobogami import data_file
    from evorobogami.study.replay import apply_step_to_design, load_replay_script

    dataset = json.loads(data_file("experiments", "synthetic-designs.json").read_text(encoding="utf-8"))
    for env, records in dataset["environments"].items():
        participants = sorted({r["participant"] for r in records})
        assert participants == [f"synthetic-{n:02d}" for n in range(1, 14)], env
        assert all(r["synthetic"] for r in records)
        assert dataset["summary"][env] == {"participants": 13, "simulations": 143, "unique_designs": len(records)}
        # The paper's H30 takes 30 designs at most 3 a person: 13 people make it possible everywhere.
        assert len(select_humans(load_designs(data_file("experiments", "synthetic-designs.json")), env, 30, 3)) == 30
    for number in (1, 2, 3):
        script = load_replay_script(data_file("replays", f"synthetic-{number:02d}.json"))
        for env, steps in script.environments.items():
            design, saved = neutral_design(), []
            for step in steps:
                design = apply_step_to_design(step, design, saved)
                if step.kind == "simulate":
                    saved.append(design)
            exported = [json.dumps(r["design"], sort_keys=True) for r in dataset["environments"][env]
                        if r["participant"] == script.participant]
            assert len(exported) == len(set(exported))  # the export keeps each design once
            assert set(exported) == {json.dumps(design_to_dict(d), sort_keys=True) for d in saved}, (
                script.participant, env)
