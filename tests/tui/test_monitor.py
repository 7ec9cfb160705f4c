"""The study monitor: the read-only status model over replayed participants, the Textual app (Pilot), the CLI."""

from __future__ import annotations

import functools
import json
import os
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from textual.widgets import DataTable

from evorobogami.cli import main
from evorobogami.sim.design import neutral_design
from evorobogami.sim.summary import EndReason, ResultSummary
from evorobogami.study import monitor as monitor_module
from evorobogami.study.config import StudyConfig
from evorobogami.study.log import read_events, utc_now_iso
from evorobogami.study.monitor import MonitorStage, StudyMonitor, held_flocks
from evorobogami.study.protocol import StudySession
from evorobogami.study.registry import events_path
from evorobogami.study.replay import load_replay_script, run_replay_headless
from evorobogami.tui.app import write_error_log
from evorobogami.tui.monitor.app import MonitorApp

REPLAYS = Path(__file__).resolve().parents[2] / "data" / "replays"
DAMAGED_TAIL = b'{"event": "simulation", "time": "2026-'
# On one worker (pytest-xdist's --dist loadgroup): the replayed data folder is made once, not once a worker.
pytestmark = pytest.mark.xdist_group("monitor")


class _StopReplayError(Exception):
    pass


@pytest.fixture(scope="session")
def monitor_config(study_config: Callable[..., StudyConfig]) -> Callable[[Path], StudyConfig]:
    return functools.partial(study_config, simulation_duration_s=0.3)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory, monitor_config) -> Path:
    """synthetic-01 finished; synthetic-02 finished, its log ending in a damaged line; synthetic-03 stopped
    3 simulations into its second environment."""
    data = tmp_path_factory.mktemp("monitor") / "data"
    config = monitor_config(data)
    for name in ("synthetic-01", "synthetic-02"):
        run_replay_headless(load_replay_script(REPLAYS / f"{name}.json"), config)
    saved = []
    script = load_replay_script(REPLAYS / "synthetic-03.json")
    stop_at = script.simulations("practice") + 11 + 3  # 3 into the second environment

    def stop_mid_environment(record: object) -> None:
        saved.append(record)
        if len(saved) == stop_at:
            raise _StopReplayError

    with pytest.raises(_StopReplayError):
        run_replay_headless(script, config, on_record=stop_mid_environment)
    with open(events_path(data, "synthetic-02"), "ab") as handle:
        handle.write(DAMAGED_TAIL)  # what a crash in the middle of a write leaves
    return data


@pytest.fixture()
def data_dir(replayed: Path, fresh_copy: Callable[[Path, str], Path]) -> Path:
    return fresh_copy(replayed, "data")


def _task_fitness(data: Path, participant: str) -> dict[str, list[float | None]]:
    events, _warnings = read_events(events_path(data, participant))
    fitness: dict[str, list[float | None]] = {}
    for event in events:
        if event["event"] == "simulation":
            fitness.setdefault(event["environment"], []).append(event["result"]["fitness"])
    return fitness


def _summary(fitness: float | None) -> ResultSummary:
    reason = EndReason.COMPLETED if fitness is not None else EndReason.UNSTABLE
    return ResultSummary(env="sine", fitness=fitness, dx=fitness, dy=0.0, reason=reason, sim_seconds=0.3,
                         wall_seconds=0.1)


def _dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _folder_state(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def test_poll_matches_the_capture_logs(data_dir: Path) -> None:
    statuses = {s.participant: s for s in StudyMonitor(data_dir).poll()}
    assert list(statuses) == ["synthetic-01", "synthetic-02", "synthetic-03"]
    for participant, status in statuses.items():
        events, _warnings = read_events(events_path(data_dir, participant))
        first = next(e for e in events if e["event"] == "session_start")
        assert status.environment_order == tuple(first["environment_order"])
        assert status.number == first["participant_number"]
        assert status.synthetic and not status.connected and status.pid is None
        assert status.connection_check == "/proc/locks"  # a closed session empties the lock file's record
        fitness = _task_fitness(data_dir, participant)[status.environment]
        assert status.simulations == len(fitness)
        assert status.last_fitness == fitness[-1]
        assert status.best_fitness == max(f for f in fitness if f is not None)
    finished = statuses["synthetic-01"]
    assert finished.stage is MonitorStage.FINISHED and finished.environment == finished.environment_order[-1]
    assert (finished.simulations, finished.budget, finished.warnings) == (11, 11, ())
    middle = statuses["synthetic-03"]
    assert middle.stage is MonitorStage.TASK and middle.stage_label == middle.environment_order[1]
    assert (middle.simulations, middle.budget) == (3, 11)
    damaged = statuses["synthetic-02"]
    assert len(damaged.warnings) == 1 and "truncated last line" in damaged.warnings[0]
    assert damaged.stage is MonitorStage.FINISHED


def test_connected_while_a_session_holds_the_lock_and_the_monitor_takes_none(data_dir: Path, monitor_config) -> None:
    monitor = StudyMonitor(data_dir)
    before = _folder_state(data_dir)
    session = StudySession.open(monitor_config(data_dir), "synthetic-03")
    try:
        status = {s.participant: s for s in monitor.poll()}["synthetic-03"]
        assert status.connected and status.pid == os.getpid()
        assert status.connection_check == "lock file pid + /proc/locks" and status.connected_since is not None
        # A new simulation shows on the next poll.
        started = utc_now_iso()
        session.record_simulation(neutral_design(), _summary(0.123), started, utc_now_iso())
        status = {s.participant: s for s in monitor.poll()}["synthetic-03"]
        assert (status.simulations, status.last_fitness) == (4, 0.123)
        # A failed evaluation is a warning.
        session.record_simulation(neutral_design(), _summary(None), started, utc_now_iso())
        status = {s.participant: s for s in monitor.poll()}["synthetic-03"]
        assert status.failed_evaluations == 1 and any("1 failed evaluations" in w for w in status.warnings)
        assert status.last_fitness is None and status.best_fitness is not None
        # Polling changes nothing in the folder, and never stops the session from writing.
        during = _folder_state(data_dir)
        for _ in range(3):
            monitor.poll()
        assert _folder_state(data_dir) == during
    finally:
        session.close()
    assert not {s.participant: s for s in monitor.poll()}["synthetic-03"].connected
    after = _folder_state(data_dir)
    changed = {name for name in before if before[name] != after.get(name)}
    assert changed == {"participants/synthetic-03/events.jsonl", "participants/synthetic-03/session.lock"}


def test_fallback_to_the_recorded_pid_without_proc_locks(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch, monitor_config
) -> None:
    monkeypatch.setattr(monitor_module, "PROC_LOCKS", data_dir / "no-such-file")
    assert held_flocks(data_dir / "no-such-file") is None
    monitor = StudyMonitor(data_dir)
    lock = data_dir / "participants" / "synthetic-03" / "session.lock"
    with StudySession.open(monitor_config(data_dir), "synthetic-03"):
        status = {s.participant: s for s in monitor.poll()}["synthetic-03"]
        assert status.connected and status.pid == os.getpid() and status.connection_check == "lock file pid"
        record = lock.read_bytes()
    status = {s.participant: s for s in monitor.poll()}["synthetic-03"]
    assert not status.connected
    # A record left behind by a process killed with SIGKILL: its pid is dead, so not connected.
    dead = json.loads(record)
    dead["pid"] = _dead_pid()
    lock.write_text(json.dumps(dead))
    status = {s.participant: s for s in monitor.poll()}["synthetic-03"]
    assert not status.connected and status.connection_check == "lock file pid"
    # No record and no /proc/locks: the pid of the last session_start, closed since.
    lock.write_text("")
    status = {s.participant: s for s in monitor.poll()}["synthetic-03"]
    assert not status.connected and status.connection_check == "session_start pid"


def test_a_stale_record_with_a_live_pid_is_caught_by_proc_locks(data_dir: Path) -> None:
    lock = data_dir / "participants" / "synthetic-03" / "session.lock"
    record = {"pid": os.getpid(), "host": socket.gethostname(), "since": "2026-01-01T10:00:00+00:00"}
    lock.write_text(json.dumps(record))  # our pid is alive, but we hold no flock on it
    status = {s.participant: s for s in StudyMonitor(data_dir).poll()}["synthetic-03"]
    assert not status.connected and status.connection_check == "lock file pid + /proc/locks"


def test_errors_log_entries_are_warnings_of_their_participant(data_dir: Path, monitor_config) -> None:
    config = monitor_config(data_dir)
    for participant in ("synthetic-01", "synthetic-01", None):
        try:
            raise ZeroDivisionError("division by zero")
        except ZeroDivisionError as error:
            write_error_log(config, error, participant)  # what the study app writes
    monitor = StudyMonitor(data_dir)
    statuses = {s.participant: s for s in monitor.poll()}
    assert any(w.startswith("2 errors in errors.log") and w.endswith("ZeroDivisionError: division by zero")
               for w in statuses["synthetic-01"].warnings)
    assert not any("errors.log" in w for w in statuses["synthetic-03"].warnings)
    assert monitor.unattributed_errors == 1


def test_once_json_and_text(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["monitor", "--data", str(data_dir), "--once", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    expected = [s.to_json() for s in StudyMonitor(data_dir).poll()]
    for got, want in zip(document["participants"], expected, strict=True):
        got.pop("stage_seconds"), want.pop("stage_seconds")  # the clock moved between the two polls
        assert got == want
    assert main(["monitor", "--data", str(data_dir), "--once"]) == 0
    text = capsys.readouterr().out
    assert "synthetic-03*" in text and "3/11" in text and "truncated last line" in text
    assert main(["monitor", "--data", str(data_dir / "missing"), "--once"]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("size", [(80, 24), (100, 30)])
async def test_app_shows_and_refreshes_the_table(data_dir: Path, size: tuple[int, int], monitor_config) -> None:
    before = _folder_state(data_dir)
    app = MonitorApp(data_dir, interval_s=0.2)
    async with app.run_test(size=size) as pilot:
        while app.polls < 1:  # the first poll runs in a thread worker
            await pilot.pause(0.05)
        table = app.query_one(DataTable)
        assert table.row_count == 3
        assert table.get_row("synthetic-03")[4] == "3/11"
        # Every column fits the terminal's width.
        assert sum(column.get_render_width(table) for column in table.columns.values()) <= size[0]
        await pilot.press("down")
        details = str(app.query_one("#details").render())
        assert "synthetic-02" in details and "truncated last line" in details
        with StudySession.open(monitor_config(data_dir), "synthetic-03") as session:
            started = utc_now_iso()
            session.record_simulation(neutral_design(), _summary(0.5), started, utc_now_iso())
            polls = app.polls
            while app.polls < polls + 2:
                await pilot.pause(0.1)
            row = table.get_row("synthetic-03")
            assert row[4] == "4/11" and row[5] == "+0.500" and str(row[8]) == "yes"
    after = _folder_state(data_dir)
    changed = {n for n in before if before[n] != after.get(n)}
    # Only what the session wrote: its log and its lock file's holder record.
    assert changed == {"participants/synthetic-03/events.jsonl", "participants/synthetic-03/session.lock"}


def test_the_monitor_follows_only_the_lines_appended_since_its_last_poll(data_dir: Path) -> None:
    """A long log is read once; each poll after that parses what was added (a line half-written is held back
    until it ends); a log replaced by a shorter one is read again from its start."""
    from evorobogami.study.log import LogFollower

    path = events_path(data_dir, "synthetic-03")
    follower = LogFollower(path, root=data_dir)
    first = [number for number, _raw in follower.read_new()]
    assert first == list(range(1, len(path.read_bytes().splitlines()) + 1))
    assert list(follower.read_new()) == []  # nothing new: nothing parsed
    monitor = StudyMonitor(data_dir)
    before = {s.participant: s for s in monitor.poll()}["synthetic-03"]
    events, _warnings = read_events(path)
    last_sim = next(e for e in reversed(events) if e["event"] == "simulation")
    again = dict(last_sim, version=last_sim["version"] + 1, time=utc_now_iso())
    line = (json.dumps(again) + "\n").encode()
    with open(path, "ab") as handle:
        handle.write(line[:40])  # a write in progress
    assert list(follower.read_new()) == [] and follower.pending == line[:40]
    middle = {s.participant: s for s in monitor.poll()}["synthetic-03"]
    assert middle.simulations == before.simulations
    with open(path, "ab") as handle:
        handle.write(line[40:])
    assert [number for number, _raw in follower.read_new()] == [len(first) + 1]
    after = {s.participant: s for s in monitor.poll()}["synthetic-03"]
    assert after.simulations == before.simulations + 1
    fresh = {s.participant: s for s in StudyMonitor(data_dir).poll()}["synthetic-03"]
    # the same as a monitor that read it all (but for the clock)
    assert (after.simulations, after.last_fitness, after.stage, after.warnings) == (
        fresh.simulations, fresh.last_fitness, fresh.stage, fresh.warnings)
    path.write_bytes(b"".join(path.read_bytes().splitlines(keepends=True)[:3]))  # replaced by a shorter log
    shorter = {s.participant: s for s in monitor.poll()}["synthetic-03"]
    assert shorter.simulations == 0 and shorter.stage is not MonitorStage.TASK
