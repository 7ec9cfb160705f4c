"""Replay scripts: the shipped examples, validation messages, the no-UI driver and synthetic participants."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from evorobogami.sim.design import design_from_dict, design_from_genome, neutral_design, set_allele
from evorobogami.study.config import load_config
from evorobogami.study.errors import ReplayScriptError
from evorobogami.study.log import read_events
from evorobogami.study.registry import events_path
from evorobogami.study.replay import (
    load_replay_script,
    replay_script_from_dict,
    run_replay_headless,
    save_replay_script,
)
from evorobogami.study.synthetic import design_assignments, generate_synthetic_script

REPLAYS = Path(__file__).resolve().parents[2] / "data" / "replays"


def base_script(**changes: Any) -> dict[str, Any]:
    data = {"format": "evorobogami-replay", "format_version": 1, "participant": "P01",
            "environments": {"ground": [{"simulate": True}], "sine": [], "valley": []}}
    data.update(changes)
    return data


def test_shipped_scripts_load_and_synthetic_ones_improve() -> None:
    paths = sorted(REPLAYS.glob("*.json"))
    scripts = {path.name: load_replay_script(path) for path in paths}
    synthetic = {name: s for name, s in scripts.items() if name.startswith("synthetic-")}
    assert len(synthetic) >= 3
    for name, script in synthetic.items():
        assert script.synthetic and script.participant == name.removesuffix(".json")
        assert "SYNTHETIC" in script.description
        assert script.expected_duration_s == 30.0
        for env in ("ground", "sine", "valley"):
            assert script.simulations(env) == 11
            fitness = script.expected_fitness[env]
            assert all(f is not None for f in fitness)
            assert list(fitness) == sorted(fitness), f"{name} {env}: fitness goes down"
            assert fitness[-1] > fitness[0], f"{name} {env}: no improvement over the updates"
    demo = scripts["demo.json"]
    kinds = {step.kind for steps in demo.environments.values() for step in steps}
    assert kinds == {"set", "load", "simulate"} and demo.practice


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"format": "other"}, "'format' must be 'evorobogami-replay'"),
        ({"format_version": 2}, "'format_version' 2 is not supported"),
        ({"participant": "../x"}, "'participant': participant ID '../x' contains '.'"),
        ({"synthetic": "yes"}, "'synthetic' must be true or false"),
        ({"extra": 1}, "unknown key 'extra'"),
        ({"environments": {"moon": []}}, "unknown task environment 'moon'"),
        ({"environments": {"ground": [{"jump": True}]}}, "environments.ground step 1: expected one of"),
        ({"environments": {"ground": [{"simulate": False}]}}, "step 1: 'simulate' must be true"),
        ({"environments": {"ground": [{"set": {"legs[7].num_links": 2}}]}},
         "environments.ground step 1: design path 'legs[7].num_links': no such allele"),
        ({"environments": {"ground": [{"set": {"body_scale.x": 3}}]}},
         "step 1: design field 'body_scale.x': 3.0 is out of range"),
        ({"environments": {"ground": [{"simulate": True}, {"load": 1}]}},
         "environments.ground step 2: 'load' 1: no such earlier design (available: 0-0)"),
        ({"practice": [{"load": -1}]}, "practice step 1: 'load' needs a design version"),
        ({"expected": {"simulation_duration_s": 30, "fitness": {"ground": [0.1, 0.2]}}},
         "expected.fitness.ground: expected a list of 1 values"),
    ],
)
def test_bad_scripts_name_the_problem(tmp_path: Path, changes: dict[str, Any], message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(base_script(**changes)))
    with pytest.raises(ReplayScriptError) as caught:
        load_replay_script(path)
    assert str(caught.value).startswith(f"replay script {path}: ")
    assert message in str(caught.value)


def test_scripts_that_do_not_fit_the_config(tmp_path: Path, study_config) -> None:
    script = replay_script_from_dict(base_script(environments={"ground": [{"simulate": True}] * 3}))
    with pytest.raises(ReplayScriptError, match="has no steps for environment 'sine'"):
        run_replay_headless(script, study_config(tmp_path))
    with pytest.raises(ReplayScriptError, match="3 simulate steps in ground, more than the budget of 2"):
        run_replay_headless(script, study_config(tmp_path, environments=["ground"], simulations_per_environment=2))
    assert not (tmp_path / "participants").exists()  # refused before anything was logged


def test_headless_demo_writes_what_the_steps_say(tmp_path: Path, study_config) -> None:
    script = load_replay_script(REPLAYS / "demo.json")
    report = run_replay_headless(script, study_config(tmp_path, min_seconds_between_simulations=20))
    assert report.simulations == 1 + 3 * 3 and not report.resumed and report.mismatches == []
    events, warnings = read_events(events_path(tmp_path, "demo"))
    assert warnings == []
    assert events[1]["synthetic"] is True  # the first session_start, after the consent
    designs = {}
    for event in events:
        if event["event"] == "simulation":
            designs.setdefault(event["environment"], []).append(design_from_dict(event["design"]))
    ground = designs["ground"]
    assert ground[0] == neutral_design()
    assert ground[1].body_scale[0] == 1.3 and ground[1].legs[1].links[1].length_scale == 1.2
    assert ground[2] == set_allele(neutral_design(), "num_legs", 6)  # load 0, then six legs
    assert designs["sine"][2] == designs["sine"][0]
    assert designs["valley"][2] == designs["valley"][1]
    ends = [e for e in events if e["event"] == "environment_end"]
    assert [e["unused_budget"] for e in ends] == [8, 8, 8]


def test_design_assignments_reproduce_any_design() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        start, target = (design_from_genome(rng.random(53)) for _ in range(2))
        design = start
        for path, value in design_assignments(start, target):
            design = set_allele(design, path, value)
        assert design == target


def test_a_synthetic_participant_improves_and_replays_to_the_same_fitness(tmp_path: Path, study_config) -> None:
    script = generate_synthetic_script("synthetic-t", seed=4, environments=("ground",), duration_s=0.5, proposals=2)
    fitness = script.expected_fitness["ground"]
    assert len(fitness) == 11 and list(fitness) == sorted(fitness) and fitness[-1] > fitness[0]
    path = tmp_path / "synthetic-t.json"
    save_replay_script(script, path)
    again = load_replay_script(path)
    assert again.to_json() == script.to_json()
    report = run_replay_headless(again, study_config(tmp_path, environments=["ground"]))
    assert report.mismatches == []
    assert report.fitness["ground"] == list(fitness)


@pytest.mark.slow
def test_shipped_synthetic_participant_reproduces_its_fitness_at_30_s(tmp_path: Path) -> None:
    script = load_replay_script(REPLAYS / "synthetic-01.json")
    config = load_config(overrides={"data_dir": tmp_path, "environments": ["ground"], "practice_enabled": False})
    report = run_replay_headless(script, config)
    assert report.fitness["ground"] == pytest.approx(list(script.expected_fitness["ground"]), rel=1e-9)
    assert report.mismatches == []
