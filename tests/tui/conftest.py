"""The app's tests: one pool of simulation workers per module, the config the snapshot tests draw, a short replay."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from evorobogami.study.config import StudyConfig
from evorobogami.tui.simulation import SimulationRunner


@pytest.fixture(scope="module")
def runner() -> Iterator[SimulationRunner]:
    with SimulationRunner() as pool:
        pool.wait_until_ready()  # as before the app: the tests' timings do not include the worker's start
        yield pool


@pytest.fixture
def config(tmp_path, monkeypatch, study_config: Callable[..., StudyConfig]) -> StudyConfig:
    """Data in ./study-data of a fresh working folder (the path on screen is the same every run), 3 simulations."""
    monkeypatch.chdir(tmp_path)
    return study_config("study-data", simulations_per_environment=3)


@pytest.fixture(scope="session")
def small_config(study_config: Callable[..., StudyConfig]) -> Callable[..., StudyConfig]:
    """``small_config(data_dir, **changes)``: the fast study with a budget of 2 simulations an environment."""
    return functools.partial(study_config, simulations_per_environment=2)


@pytest.fixture
def short_replay_script(tmp_path) -> Callable[[str], Path]:
    """``short_replay_script(participant)``: a replay script file with every step type (set, load, simulate) in 4
    simulations, the practice's and three in Ground; the other environments are left at once. For the tests whose
    property does not need the demo's 10 simulations (a busy machine, two participants at once, kill -9)."""

    def write(participant: str) -> Path:
        path = tmp_path / f"short-{participant}.json"
        path.write_text(json.dumps({
            "format": "evorobogami-replay", "format_version": 1, "participant": participant, "synthetic": True,
            "practice": [{"simulate": True}],
            "environments": {
                "ground": [{"simulate": True}, {"set": {"num_legs": 6, "body_scale.x": 1.3}}, {"simulate": True},
                           {"load": 0}, {"simulate": True}],
                "sine": [], "valley": [],
            },
        }))
        return path

    return write
