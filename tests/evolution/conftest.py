"""The evolution and analysis tests: a campaign's input files, written into a test's folder."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from evorobogami.sim.design import design_from_genome, design_to_dict


def _write_dataset(path: Path, participants: int = 3, versions: int = 2,
                   envs: tuple[str, ...] = ("ground", "sine")) -> Path:
    """An export-format dataset with assigned fitness values (test input, not results)."""
    rng = np.random.default_rng(42)
    environments = {}
    for env in envs:
        environments[env] = [
            {"participant": f"P{p:02d}", "version": v, "fitness": float(rng.normal(0.05, 0.05)), "synthetic": False,
             "design": design_to_dict(design_from_genome(rng.random(53)))}
            for p in range(participants) for v in range(versions)
        ]
    path.write_text(json.dumps({"format": "evorobogami-designs", "format_version": 1, "environments": environments}))
    return path


def _write_config(folder: Path, body: str) -> Path:
    path = folder / "campaign.toml"
    path.write_text(body)
    return path


@pytest.fixture(scope="session")
def write_dataset() -> Callable[..., Path]:
    """``write_dataset(path, participants=3, versions=2, envs=("ground", "sine"))``: a seeded seed dataset."""
    return _write_dataset


@pytest.fixture(scope="session")
def write_config() -> Callable[[Path, str], Path]:
    """``write_config(folder, body)``: ``body`` as the folder's campaign.toml."""
    return _write_config
