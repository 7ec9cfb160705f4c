"""kill -9 leaves nothing behind: the study app, a replay and an evolution pool each take their workers with them.

Each test starts the real command in a subprocess, waits until its worker
processes are up (the fork server, its worker, the resource tracker), records
every descendant, kills the command with SIGKILL and asserts that none of the
descendants is still alive 5 s later. Before the fix all three survived,
owned by PID 1, for as long as anyone looked (50 minutes in issue 8).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import psutil
import pytest
from processes import EVOROBOGAMI, ROOT, PtyProcess, describe, end_within, kill_all, wait_until

DEMO_SCRIPT = ROOT / "data" / "replays" / "demo.json"
FORKSERVER_MAIN = "from multiprocessing.forkserver import main"
ORPHAN_DEADLINE_S = 5.0


def workers_up(pid: int, *, workers: int) -> list[psutil.Process]:
    """Every descendant of ``pid`` once its fork server has ``workers`` children (waits up to 60 s)."""

    def forkserver_children() -> int:
        for child in psutil.Process(pid).children(recursive=True):
            try:
                if FORKSERVER_MAIN in " ".join(child.cmdline()):
                    return len(child.children())
            except psutil.NoSuchProcess:
                continue
        return 0

    wait_until(lambda: forkserver_children() >= workers, 60, f"{workers} worker process(es) of pid {pid}")
    return psutil.Process(pid).children(recursive=True)


def assert_killing_leaves_nothing(pid: int, descendants: list[psutil.Process]) -> None:
    assert len(descendants) >= 3, describe(descendants)  # fork server, worker(s), resource tracker
    os.kill(pid, signal.SIGKILL)
    survivors = end_within(descendants, ORPHAN_DEADLINE_S)
    seen = describe(survivors)
    kill_all(survivors)  # leave nothing behind even when the assertion fails
    assert not survivors, f"still alive {ORPHAN_DEADLINE_S:.0f} s after kill -9 of {pid}:\n{seen}"


@pytest.mark.slow
def test_kill_9_of_the_study_app_leaves_no_process(tmp_path: Path):
    env = dict(os.environ, TERM="xterm-256color", PYOPENGL_PLATFORM="osmesa")
    app = PtyProcess([str(EVOROBOGAMI), "study", "--data", str(tmp_path / "data"), "--participant", "P01",
                      "--no-preview"], env=env)
    try:
        descendants = workers_up(app.process.pid, workers=1)
        wait_until(lambda: b"I agree" in app.output, 60, "the app's first screen (consent)")  # App.run() is under way
        assert_killing_leaves_nothing(app.process.pid, descendants)
    finally:
        app.close()


@pytest.mark.slow
def test_kill_9_of_a_replay_leaves_no_process(tmp_path: Path):
    config = tmp_path / "short.toml"
    config.write_text("simulation_duration_s = 0.5\nmin_seconds_between_simulations = 0\n")
    log = tmp_path / "data" / "participants" / "demo" / "events.jsonl"
    replay = subprocess.Popen([str(EVOROBOGAMI), "replay", str(DEMO_SCRIPT), "--data", str(tmp_path / "data"),
                               "--config", str(config), "--no-preview"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        descendants = workers_up(replay.pid, workers=1)
        wait_until(lambda: log.exists() and '"event": "simulation"' in log.read_text(), 60, "a first simulation")
        assert_killing_leaves_nothing(replay.pid, descendants)
    finally:
        replay.kill()
        replay.wait()


def test_kill_9_of_an_evolution_pool_leaves_no_process():
    code = textwrap.dedent("""
        import time
        import numpy as np
        from evorobogami.evolution.evaluation import ProcessPoolEvaluator
        from evorobogami.sim.design import design_to_genome, neutral_design

        if __name__ == "__main__":
            pool = ProcessPoolEvaluator(2)
            genome = np.asarray(design_to_genome(neutral_design()))
            pool.evaluate(np.stack([genome, genome]), "ground", 0.2)
            print("evaluated", flush=True)
            time.sleep(120)
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "evaluated"
        descendants = workers_up(child.pid, workers=2)
        assert_killing_leaves_nothing(child.pid, descendants)
    finally:
        child.kill()
        child.wait()
