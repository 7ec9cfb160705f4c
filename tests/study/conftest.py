"""The study package's tests: sessions driven through study/ directly, 3 simulations an environment."""

from __future__ import annotations

import functools
from collections.abc import Callable

import pytest

from evorobogami.study.config import StudyConfig


@pytest.fixture(scope="session")
def make_config(study_config: Callable[..., StudyConfig]) -> Callable[..., StudyConfig]:
    """``make_config(data_dir, **changes)``: the fast study with a budget of 3 simulations an environment."""
    return functools.partial(study_config, simulations_per_environment=3)
