"""Crash safety and concurrency with real processes: kill -9 mid-environment, the same ID twice, several at once."""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from evorobogami.sim.design import design_from_dict
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import SessionLockedError
from evorobogami.study.log import read_events
from evorobogami.study.protocol import Stage, StudySession, session_lock_holder, take_over_session
from evorobogami.study.registry import REGISTRY_FILE, events_path
from evorobogami.study.replay import replay_script_from_dict, run_replay_headless

ROOT = Path(__file__).resolve().parents[2]
BUDGET = 5
CHILD_REPLAY = """
import json, sys
from evorobogami.study.config import load_config
from evorobogami.study.replay import load_replay_script, run_replay_headless
args = json.loads(sys.argv[1])
report = run_replay_headless(
    load_replay_script(args["script"]), load_config(overrides=args["overrides"]),
    on_record=lambda r: print("recorded", r.environment, r.version, flush=True),
)
print("done", report.simulations, flush=True)
"""
CHILD_HOLD_GRACEFUL = """
import json, signal, sys, time
from evorobogami.study.config import load_config
from evorobogami.study.protocol import StudySession
args = json.loads(sys.argv[1])
session = StudySession.open(load_config(overrides=args["overrides"]), args["participant"])
def end(signum, frame):
    session.close()  # saves (logs session_close) and lets the lock go
    print("closed", flush=True)
    sys.exit(0)
signal.signal(signal.SIGTERM, end)
session.accept_consent()
print("open", flush=True)
time.sleep(60)
"""
CHILD_HOLD = """
import json, sys, time
from evorobogami.study.config import load_config
from evorobogami.study.protocol import StudySession
args = json.loads(sys.argv[1])
session = StudySession.open(load_config(overrides=args["overrides"]), args["participant"])
session.accept_consent()
print("open", flush=True)
time.sleep(60)
"""


@pytest.fixture(scope="session")
def overrides(study_overrides: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    """The fast study's overrides with a budget of BUDGET simulations an environment (for the child processes)."""
    return functools.partial(study_overrides, simulations_per_environment=BUDGET)


@pytest.fixture(scope="session")
def config_of(study_config: Callable[..., StudyConfig]) -> Callable[..., StudyConfig]:
    return functools.partial(study_config, simulations_per_environment=BUDGET)


def script_data(participant: str) -> dict[str, Any]:
    steps = [
        {"simulate": True},
        {"set": {"num_legs": 6}},
        {"simulate": True},
        {"set": {"body_scale.x": 1.3, "legs[0].links[0].length_scale": 1.2}},
        {"simulate": True},
        {"load": 0},
        {"set": {"body_shape": 2}},
        {"simulate": True},
    ]
    return {"format": "evorobogami-replay", "format_version": 1, "participant": participant, "synthetic": True,
            "practice": [{"simulate": True}], "environments": {env: steps for env in ("ground", "sine", "valley")}}


def write_script(tmp_path: Path, participant: str) -> Path:
    path = tmp_path / f"{participant}.json"
    path.write_text(json.dumps(script_data(participant)))
    return path


def start_child(code: str, args: dict[str, Any]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", code, json.dumps(args)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True,
    )


def task_results(data_dir: Path, participant: str) -> dict[str, list[tuple[Any, Any]]]:
    events, warnings = read_events(events_path(data_dir, participant))
    assert warnings == []
    results: dict[str, list[tuple[Any, Any]]] = {}
    for event in events:
        if event["event"] == "simulation":
            results.setdefault(event["environment"], []).append((event["design"], event["result"]["fitness"]))
    return results


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, config_of) -> dict[str, list[tuple[Any, Any]]]:
    """Per environment, the (design, fitness) sequence of an uninterrupted run of the same script."""
    data_dir = tmp_path_factory.mktemp("reference")
    run_replay_headless(replay_script_from_dict(script_data("ref")), config_of(data_dir))
    return task_results(data_dir, "ref")


def test_kill_9_mid_environment_loses_nothing_completed(tmp_path: Path, reference: dict, overrides, config_of) -> None:
    data_dir = tmp_path / "data"
    child = start_child(CHILD_REPLAY, {"script": str(write_script(tmp_path, "P01")), "overrides": overrides(data_dir)})
    assert child.stdout is not None
    seen = []
    for line in child.stdout:
        seen.append(line.split()[1:])
        if len(seen) == 3:  # the practice simulation and two in the first task environment
            child.send_signal(signal.SIGKILL)
            break
    child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    assert seen[0] == ["practice", "0"] and seen[2][1] == "1"
    first_env = seen[1][0]

    session = StudySession.open(config_of(data_dir), "P01")
    first_line = read_events(session.log_path)[0][1]  # the first session_start, after the consent
    assert len(session.warnings) <= 1 and all("truncated last line" in w for w in session.warnings)
    assert session.stage is Stage.TASK
    assert session.environment_order == tuple(first_line["environment_order"])
    assert session.current_environment == first_env == session.environment_order[0]
    saved = session.history(first_env)
    assert len(saved) in (2, 3)  # the two reported, and perhaps the one in flight had finished
    assert session.remaining_simulations == BUDGET - len(saved)
    assert [(r.design, r.fitness) for r in saved] == [
        (design_from_dict(design), fitness) for design, fitness in reference[first_env][: len(saved)]
    ]
    session.close()

    report = run_replay_headless(replay_script_from_dict(script_data("P01")), config_of(data_dir))
    assert report.resumed
    assert task_results(data_dir, "P01") == reference


@pytest.mark.slow
def test_kill_9_at_arbitrary_moments_then_resume(tmp_path: Path, overrides, config_of) -> None:
    # Longer walks, so that the kills land while simulations and their writes are under way.
    slower = {"simulation_duration_s": 4.0}
    run_replay_headless(replay_script_from_dict(script_data("ref")), config_of(tmp_path / "ref", **slower))
    expected = task_results(tmp_path / "ref", "ref")
    data_dir = tmp_path / "data"
    args = {"script": str(write_script(tmp_path, "P02")), "overrides": overrides(data_dir, **slower)}
    counts = []
    for delay in (0.0, 0.03, 0.07, 0.12, 0.2, 0.3, 0.45):
        child = start_child(CHILD_REPLAY, args)
        assert child.stdout is not None
        line = child.stdout.readline()  # the first simulation this process saved
        time.sleep(delay)
        child.kill()
        child.wait(timeout=30)
        events, warnings = read_events(events_path(data_dir, "P02"))
        assert len(warnings) <= 1 and all("truncated last line" in w for w in warnings)
        counts.append(sum(e["event"] == "simulation" for e in events))
        if not line.startswith("recorded") or any(e["event"] == "session_end" for e in events):
            break
    print("simulations saved after each kill:", counts)
    assert counts == sorted(counts)  # nothing saved is ever lost
    assert len(set(counts)) >= 3  # the kills did land at different points
    child = start_child(CHILD_REPLAY, args)
    _out, err = child.communicate(timeout=120)
    if child.returncode != 0:
        assert "the study is complete for participant P02" in err  # a kill landed after the very last event
    assert task_results(data_dir, "P02") == expected


def test_same_participant_in_two_processes(tmp_path: Path, overrides, config_of) -> None:
    data_dir = tmp_path / "data"
    holder = start_child(CHILD_HOLD, {"participant": "P03", "overrides": overrides(data_dir)})
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "open"
        with pytest.raises(SessionLockedError) as caught:
            StudySession.open(config_of(data_dir), "P03")
        since = caught.value.since
        assert caught.value.pid == holder.pid and since is not None
        assert str(caught.value) == (
            f"P03 is open in another connection since {since.astimezone():%H:%M} (process {holder.pid}); "
            "close that one first or take it over"
        )
    finally:
        holder.kill()
        holder.wait(timeout=30)
    with StudySession.open(config_of(data_dir), "P03") as session:  # a dead holder's lock goes with it
        assert session.stage is Stage.TUTORIAL and session.warnings == []
    events, warnings = read_events(events_path(data_dir, "P03"))
    assert warnings == [] and [e["event"] for e in events].count("session_start") == 2


@pytest.mark.slow
def test_several_participants_at_once(tmp_path: Path, reference: dict, overrides) -> None:
    data_dir = tmp_path / "data"
    names = ["A1", "B2", "C3"]
    children = [
        start_child(CHILD_REPLAY, {"script": str(write_script(tmp_path, name)),
                                   "overrides": overrides(data_dir, order_mode="latin_square")})
        for name in names
    ]
    for child in children:
        out, err = child.communicate(timeout=180)
        assert child.returncode == 0, err
        assert out.splitlines()[-1] == "done 13"
    orders = set()
    for name in names:
        assert task_results(data_dir, name) == reference
        events, _ = read_events(events_path(data_dir, name))
        assert {e.get("participant") for e in events if e["event"] == "session_start"} == {name}
        orders.add(tuple(events[1]["environment_order"]))
    assert len(orders) == 3  # latin-square rows 1, 2, 3
    registry, warnings = read_events(data_dir / REGISTRY_FILE)
    assert warnings == [] and sorted(e["number"] for e in registry) == [1, 2, 3]
    assert sorted(os.listdir(data_dir / "participants")) == names


@pytest.mark.parametrize("graceful", [True, False])
def test_take_over_ends_the_other_connection_and_continues_here(
    tmp_path: Path, graceful: bool, overrides, config_of
) -> None:
    data_dir = tmp_path / "data"
    config = config_of(data_dir)
    assert session_lock_holder(config, "P04") is None
    code = CHILD_HOLD_GRACEFUL if graceful else CHILD_HOLD
    holder = start_child(code, {"participant": "P04", "overrides": overrides(data_dir)})
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "open"
        found = session_lock_holder(config, "P04")  # what the welcome screen asks right after the ID
        assert found is not None and found.pid == holder.pid and found.alive()
        assert found.since is not None and abs(found.since.timestamp() - time.time()) < 60
        with take_over_session(config, "P04", timeout_s=20) as session:
            assert holder.wait(timeout=5) == (0 if graceful else -signal.SIGTERM)
            assert session.stage is Stage.TUTORIAL  # where the other connection was
            assert session_lock_holder(config, "P04").pid == os.getpid()
    finally:
        if holder.poll() is None:
            holder.kill()
        holder.wait(timeout=30)
    kinds = [e["event"] for e in read_events(events_path(data_dir, "P04"))[0]]
    closes = ["session_close"] if graceful else []
    assert kinds == ["consent", "session_start", *closes, "session_start", "session_close"]


def test_take_over_refuses_a_holder_it_cannot_end(tmp_path: Path, overrides, config_of) -> None:
    data_dir = tmp_path / "data"
    holder = start_child(CHILD_HOLD_GRACEFUL.replace("signal.signal(signal.SIGTERM, end)",
                                                     "signal.signal(signal.SIGTERM, signal.SIG_IGN)"),
                         {"participant": "P05", "overrides": overrides(data_dir)})
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "open"
        with pytest.raises(SessionLockedError, match=r"did not close within 1 s of being asked to") as caught:
            take_over_session(config_of(data_dir), "P05", timeout_s=1)
        assert caught.value.pid == holder.pid
        assert holder.poll() is None  # still running: nothing else was done to it
    finally:
        holder.kill()
        holder.wait(timeout=30)
