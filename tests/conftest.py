"""Test-wide settings and fixtures: reproducible property-based examples, no process left behind by the suite,
the slow tests first, and the small, fast study config that the study, app and end-to-end tests start from.

Hypothesis would otherwise pick new random examples each run; derandomised, a
CI result is reproducible (the examples depend only on the test's code).

Processes: many tests start real processes (worker pools, the app, replays
that are killed with SIGKILL, sshd, textual-serve). The pytest process makes
itself a child subreaper, so that anything those leave behind is re-parented
to it instead of to PID 1, and at the end of the session every descendant but
pytest's own fork server and resource tracker (which end when pytest exits)
must have ended: a leftover fails the session's last test teardown with its
command line, and is killed.
"""

from __future__ import annotations

import ctypes
import multiprocessing.forkserver
import multiprocessing.resource_tracker
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psutil
import pytest
from hypothesis import settings
from processes import describe, end_within, kill_all

from evorobogami.study.config import StudyConfig, load_config

settings.register_profile("reproducible", derandomize=True, print_blob=True)
settings.load_profile("reproducible")

PR_SET_CHILD_SUBREAPER = 36
LEFTOVER_GRACE_S = 5.0


def _become_subreaper() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_CHILD_SUBREAPER) failed")


def _own_pool_services() -> set[int]:
    """pytest's own fork server and resource tracker: they serve every pool of this process until it exits.

    multiprocessing has no public way to ask for their pids; these private attributes have held them
    since Python 3.4 and are read only here.
    """
    pids = {
        getattr(multiprocessing.forkserver._forkserver, "_forkserver_pid", None),
        getattr(multiprocessing.resource_tracker._resource_tracker, "_pid", None),
    }
    return {pid for pid in pids if pid is not None}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The slow tests first (in their files' order), so that the workers end together on short ones."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="session", autouse=True)
def no_process_left_behind():
    _become_subreaper()
    yield
    own = _own_pool_services()
    me = psutil.Process(os.getpid())
    leftovers = [p for p in me.children(recursive=True) if p.pid not in own]
    survivors = end_within(leftovers, LEFTOVER_GRACE_S)
    seen = describe(survivors)
    kill_all(survivors)
    assert not survivors, f"the tests left these processes behind (now killed):\n{seen}"


@pytest.fixture
def fresh_copy(tmp_path: Path) -> Callable[[Path, str], Path]:
    """``fresh_copy(folder, name)``: a copy of ``folder`` at ``tmp_path / name``, for a test that changes what a
    module-scoped fixture made once (the next test gets the original again)."""

    def make(folder: Path, name: str) -> Path:
        copy = tmp_path / name
        shutil.copytree(folder, copy)
        return copy

    return make


# ---------------------------------------------------------------- a small, fast study

# Half-second simulations, no wait between two of them and no practice clock: what the tests of the study, the
# app and the end-to-end runs start from (each changes what it needs through the factory's keywords).
FAST_STUDY: dict[str, Any] = {"simulation_duration_s": 0.5, "min_seconds_between_simulations": 0,
                              "practice_time_limit_s": 0}


@pytest.fixture(scope="session")
def study_overrides() -> Callable[..., dict[str, Any]]:
    """``study_overrides(data_dir, **changes)``: FAST_STUDY with its data in ``data_dir``, as the overrides that
    ``load_config`` takes (plain JSON values, so that a test can hand them to a subprocess)."""

    def make(data_dir: Path | str, **changes: Any) -> dict[str, Any]:
        return {"data_dir": str(data_dir), **FAST_STUDY, **changes}

    return make


@pytest.fixture(scope="session")
def study_config(study_overrides: Callable[..., dict[str, Any]]) -> Callable[..., StudyConfig]:
    """``study_config(data_dir, **changes)``: the loaded StudyConfig of ``study_overrides(data_dir, **changes)``."""

    def make(data_dir: Path | str, **changes: Any) -> StudyConfig:
        return load_config(overrides=study_overrides(data_dir, **changes))

    return make
