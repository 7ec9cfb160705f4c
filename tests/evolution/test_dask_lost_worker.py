"""A real `dask scheduler` and two real `dask worker` processes; one worker is killed (SIGKILL) mid-batch.

The scheduler gives the lost worker's tasks to the other one, and the run ends with the archive of a run on one
machine, bit for bit (a preempted or rebooted node costs time, not the run).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from evorobogami.evolution.evaluation import DaskEvaluator
from evorobogami.evolution.run import RunConfig, RunResult, run_map_elites
from evorobogami.evolution.run_folder import ARCHIVE_FILE, METRIC_COLUMNS, RunFolder

DASK = Path(sys.executable).parent / "dask"
CONFIG = RunConfig(env="ground", seed=21, iterations=2, batch_size=6, initial_population=6, duration_s=1.0)


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([str(DASK), *args], stdin=subprocess.DEVNULL, stdout=log.open("wb"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def _end(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=30)


@pytest.mark.slow
def test_a_dask_worker_killed_mid_batch_leaves_the_archive_identical(tmp_path: Path) -> None:
    from distributed import Client

    reference = tmp_path / "reference"
    run_map_elites(CONFIG, reference)

    scheduler_file = tmp_path / "scheduler.json"
    processes = [_start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                         str(scheduler_file)], tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 120
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            assert time.monotonic() < deadline, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        for name in ("victim", "survivor"):  # no nanny: a killed worker stays dead, as a lost node does
            processes.append(_start(["worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                     "--host", "127.0.0.1", "--name", name], tmp_path / f"{name}.log"))
        victim = processes[1]
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            workers = client.scheduler_info()["workers"]
            victim_address = next(a for a, w in workers.items() if w["name"] == "victim")
            outcome: dict[str, RunResult | BaseException] = {}

            def run() -> None:
                try:
                    outcome["result"] = run_map_elites(CONFIG, tmp_path / "dask",
                                                       evaluator=DaskEvaluator(client=client))
                except BaseException as exc:
                    outcome["error"] = exc

            thread = threading.Thread(target=run)
            thread.start()
            killed_while = None
            busy_since = None
            while thread.is_alive() and killed_while is None:
                processing = client.processing(workers=[victim_address]).get(victim_address, ())
                if processing and busy_since is None:
                    busy_since = time.monotonic()
                if processing and time.monotonic() - busy_since > 0.5:  # well into a simulation of 1 s
                    killed_while = list(processing)
                    victim.send_signal(signal.SIGKILL)
                time.sleep(0.05)
            thread.join(timeout=600)
        assert killed_while, "the victim never ran a task before the run ended: nothing was tested"
        assert victim.wait(timeout=30) == -signal.SIGKILL
        assert "error" not in outcome, outcome.get("error")
    finally:
        for process in processes:
            _end(process)
    assert (tmp_path / "dask" / ARCHIVE_FILE).read_bytes() == (reference / ARCHIVE_FILE).read_bytes()
    a, b = RunFolder(reference).read_metrics(), RunFolder(tmp_path / "dask").read_metrics()
    for column in METRIC_COLUMNS:
        if column not in ("eval_seconds", "wall_seconds"):
            assert np.array_equal(a[column], b[column], equal_nan=True), column
    assert b["failed_evaluations"][-1] == a["failed_evaluations"][-1]  # no lost task counted as a failed one
