"""The app's tests: one pool of simulation workers per module, and the config the snapshot tests draw."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator

import pytest

from evorobogami.study.config import StudyConfig
from evorobogami.tui.simulation import SimulationRunner


@pytest.fixture(scope="module")
def runner() -> Iterator[SimulationRunner]:
    with SimulationRunner() as pool:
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
