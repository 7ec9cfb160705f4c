"""One writer per run folder and per campaign folder: real processes, a real lock, rows that never interleave."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from evorobogami.cli import main
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import CAMPAIGN_LOCK, LINEAGE_FILE, RUN_LOCK, RunFolder

CAMPAIGN = """name = "tiny"
environments = ["ground"]
conditions = ["H0"]
repeats = 1
seed = 5
iterations = 1
batch_size = 2
initial_population = 2
duration_s = 0.2
workers = 1
"""


def _cli(*args: object) -> list[str]:
    return [sys.executable, "-m", "evorobogami.cli", *map(str, args)]


def _wait_for_holder(lock: Path, pid: int, process: subprocess.Popen[str], timeout_s: float = 120.0) -> None:
    """Until ``pid`` has written itself into ``lock`` (it holds the flock from then on)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if lock.exists() and f'"pid": {pid},' in lock.read_text():
            return
        if process.poll() is not None:
            raise AssertionError(f"the first writer ended ({process.returncode}) before it took the lock: "
                                 f"{process.communicate()}")
        time.sleep(0.05)
    raise AssertionError(f"{lock} never named pid {pid}")


def _one_line(stderr: str) -> str:
    lines = stderr.strip("\n").split("\n")
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture()
def short_run(tmp_path: Path) -> Path:
    out = tmp_path / "run"
    run_map_elites(RunConfig(env="ground", seed=3, iterations=1, batch_size=3, initial_population=3,
                             duration_s=0.2), out)
    return out


@pytest.mark.slow
def test_two_evolve_resume_on_one_run_folder_never_interleave(short_run: Path, tmp_path: Path) -> None:
    """The second `evolve --resume` is refused with one line, exit 2, while the first runs; the first's rows are
    whole and in order (before the lock: 39 rows instead of 22, iterations 0 1 2 3 4 5 6 4 7 5 ...)."""
    args = ("evolve", "--out", short_run, "--resume", "--iterations", 8, "--workers", 1, "--no-progress")
    first = subprocess.Popen(_cli(*args), cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_holder(short_run / RUN_LOCK, first.pid, first)
        second = subprocess.run(_cli(*args), cwd=tmp_path, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                timeout=120)
        assert first.poll() is None, "the first writer ended before the second was tried: the test proves nothing"
        line = _one_line(second.stderr)
        assert second.returncode == 2
        assert line.startswith("evorobogami evolve: error: run folder") and "in use by another writer" in line
        assert f"pid {first.pid}" in line
        _out, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, err
    metrics = RunFolder(short_run).read_metrics()
    assert list(metrics["iteration"]) == list(range(9))
    lineage = (short_run / LINEAGE_FILE).read_text().splitlines()
    assert len(lineage) == 1 + 3 + 8 * 3  # header, initial population, 8 iterations of 3: no row twice, none torn
    assert (short_run / RUN_LOCK).read_bytes() == b""  # the holder record goes with the holder


def test_a_run_folder_held_by_another_process_is_refused_before_anything_changes(short_run: Path,
                                                                                 capsys) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from evorobogami.evolution.run_folder import RunFolder\n"
         f"with RunFolder({str(short_run)!r}).lock():\n    print('held', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"  # type: ignore[union-attr]
        before = {p.name: p.read_bytes() for p in short_run.iterdir() if p.name != RUN_LOCK}
        status = main(["evolve", "--out", str(short_run), "--resume", "--iterations", "2", "--workers", "1",
                       "--no-progress"])
        assert status == 2
        assert f"pid {holder.pid}" in _one_line(capsys.readouterr().err)
        assert {p.name: p.read_bytes() for p in short_run.iterdir() if p.name != RUN_LOCK} == before
    finally:
        holder.communicate("")
    # once the holder has gone, the same command resumes
    assert main(["evolve", "--out", str(short_run), "--resume", "--iterations", "2", "--workers", "1",
                 "--no-progress"]) == 0


def test_a_campaign_folder_has_one_writer(tmp_path: Path, capsys) -> None:
    config = tmp_path / "tiny.toml"
    config.write_text(CAMPAIGN)
    runs = tmp_path / "runs"
    runs.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from evorobogami.evolution.run_folder import campaign_folder_lock\n"
         f"with campaign_folder_lock({str(runs)!r}):\n    print('held', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"  # type: ignore[union-attr]
        assert main(["experiment", str(config), "--out", str(runs), "--no-progress"]) == 2
        line = _one_line(capsys.readouterr().err)
        assert "campaign's runs folder" in line and "in use by another writer" in line
        assert sorted(p.name for p in runs.iterdir()) == [CAMPAIGN_LOCK]  # no run was started
    finally:
        holder.communicate("")
    assert main(["experiment", str(config), "--out", str(runs), "--no-progress"]) == 0
    assert RunFolder(runs / "ground" / "H0" / "rep-01").is_complete()


def test_the_lock_is_taken_again_in_the_same_process_and_refused_to_another_open(tmp_path: Path) -> None:
    """Nested in one process (the CLI, then run_map_elites) it is held once; released, anyone may take it."""
    from evorobogami.evolution.errors import RunDirectoryError
    from evorobogami.files import open_lock_file, try_flock

    folder = RunFolder(tmp_path)
    with folder.lock(), folder.lock():
        fd = open_lock_file(tmp_path / RUN_LOCK, root=tmp_path, what="a lock file", error=RunDirectoryError)
        try:
            assert not try_flock(fd)  # another open file description: refused, as another process would be
        finally:
            os.close(fd)
        assert f'"pid": {os.getpid()},' in (tmp_path / RUN_LOCK).read_text()
    fd = open_lock_file(tmp_path / RUN_LOCK, root=tmp_path, what="a lock file", error=RunDirectoryError)
    try:
        assert try_flock(fd)
    finally:
        os.close(fd)
