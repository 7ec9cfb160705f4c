"""Skilled synthetic participants: seeded, every design new, replayed through the study protocol and exported."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from evorobogami.sim.design import allele_paths, get_allele, neutral_design
from evorobogami.sim.parts import SCALE_RANGE
from evorobogami.study.replay import load_replay_script
from evorobogami.study.synthetic import (
    SKILLS,
    CachedSimulator,
    Skill,
    cohort_summary,
    make_cohort,
    prior_edit,
    skilled_climb_environment,
)

# Tiny but real: the real simulator with 0.5 s walks and 0.25 s imagined ones.
TINY = Skill("tiny", ideas=3, prior=0.7, noise_m=0.01, imagine_s=0.25)


def test_prior_edits_change_the_design_within_the_allele_ranges():
    rng = np.random.default_rng(3)
    design = neutral_design()
    for _ in range(40):
        edited = prior_edit(design, "sine", rng)
        assert edited != design
        for path in allele_paths(edited):
            if path.endswith("length_scale") or path.startswith("body_scale"):
                assert SCALE_RANGE[0] <= get_allele(edited, path) <= SCALE_RANGE[1]
        design = edited


def test_a_skilled_climb_is_seeded_and_never_simulates_a_design_twice():
    steps_and_fitness = []
    for _ in range(2):
        simulator = CachedSimulator()
        steps, fitness = skilled_climb_environment("sine", TINY, np.random.default_rng(11), simulate_fn=simulator,
                                                   duration_s=0.5)
        steps_and_fitness.append((steps, fitness))
        assert len(fitness) == 11 and all(f is not None for f in fitness)
        walked = [key for key in simulator.results if key[2] == 0.5]
        assert len(walked) == 11 and len({key[0] for key in walked}) == 11  # a new design each version
        assert sum(key[2] == 0.25 for key in simulator.results) <= 11 * TINY.ideas
    assert steps_and_fitness[0] == steps_and_fitness[1]


def test_the_shipped_levels_rise_in_ideas_and_priors_and_fall_in_noise():
    levels = [SKILLS[name] for name in ("novice", "intermediate", "expert")]
    assert [s.ideas for s in levels] == sorted(s.ideas for s in levels)
    assert [s.prior for s in levels] == sorted(s.prior for s in levels)
    assert [s.noise_m for s in levels[1:]] == sorted((s.noise_m for s in levels[1:]), reverse=True)


@pytest.mark.slow
def test_a_cohort_is_replayed_exported_labelled_synthetic_and_grows_an_environment_unchanged(tmp_path: Path):
    replays = tmp_path / "replays"
    first = make_cohort(TINY, 2, seed=5, replays_dir=replays, dataset_path=tmp_path / "sine.json",
                        environments=("sine",), duration_s=0.5, log=lambda line: None)
    assert [env for env, records in first["environments"].items() if records] == ["sine"]
    records = first["environments"]["sine"]
    assert {r["participant"] for r in records} == {"synthetic-tiny-01", "synthetic-tiny-02"}
    assert all(r["synthetic"] for r in records) and len(records) == 22  # every design new: none dropped
    script = load_replay_script(replays / "synthetic-tiny-01.json")
    assert script.synthetic and "SYNTHETIC" in script.description and "skill 'tiny'" in script.description
    assert [r["fitness"] for r in records if r["participant"] == "synthetic-tiny-01"] == pytest.approx(
        list(script.expected_fitness["sine"]))
    grown = make_cohort(TINY, 2, seed=5, replays_dir=replays, dataset_path=tmp_path / "both.json",
                        environments=("ground", "sine"), duration_s=0.5, log=lambda line: None)
    assert grown["environments"]["sine"] == records  # the Sine replayed again from the saved scripts, the same
    assert len(grown["environments"]["ground"]) == 22
    assert json.loads((tmp_path / "both.json").read_text())["environments"]["sine"] == records
    assert "sine mean" in cohort_summary(grown) and "ground mean" in cohort_summary(grown)
    with pytest.raises(ValueError, match="another skill, seed or duration"):
        make_cohort(TINY, 2, seed=6, replays_dir=replays, dataset_path=tmp_path / "x.json", environments=("sine",),
                    duration_s=0.5)


def test_the_committed_cohorts_are_labelled_synthetic_and_match_their_scripts():
    root = Path(__file__).resolve().parents[2] / "data"
    for name in ("novice", "intermediate", "expert"):
        dataset = json.loads((root / "experiments" / f"synthetic-skill-{name}.json").read_text())
        sine = dataset["environments"]["sine"]
        participants = sorted({r["participant"] for r in sine})
        assert participants == [f"synthetic-{name}-{n:02d}" for n in range(1, 14)]
        assert all(r["synthetic"] for env in dataset["environments"].values() for r in env)
        assert {env: len(records) for env, records in dataset["environments"].items()} == {
            "ground": 143, "sine": 143, "valley": 143}  # 13 x 11, every design new
        for participant in participants[:2]:
            script = load_replay_script(root / "replays" / "synthetic-skill" / f"{participant}.json")
            assert f"skill '{name}'" in script.description and script.synthetic
            for env, records in dataset["environments"].items():
                assert script.simulations(env) == 11
                mine = [r["fitness"] for r in records if r["participant"] == participant]
                assert mine == pytest.approx(list(script.expected_fitness[env]))
