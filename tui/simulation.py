"""Simulations off the UI: one worker process, started before the app takes the terminal.

A multiprocessing start inside a running Textual app fails with the spawn
method (Textual issue 3593: Textual's stdout/stderr replacements have no file
descriptors to pass on). So the pool uses the forkserver method and is warmed
up (fork server and worker started) before ``App.run()``; a worker that dies
later is replaced by the fork server, which needs no file descriptors from
the app. dartpy holds the GIL while it steps, so a thread would freeze the UI:
a process keeps it responsive. The pool comes from ``evorobogami.workers``, whose
workers end when the app's process ends, however it ends (a kill -9 or a
dropped SSH connection leaves no fork server, worker or resource tracker behind).
"""

from __future__ import annotations

import asyncio
import multiprocessing.forkserver
import threading
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING

from evorobogami.sim.design import Design
from evorobogami.sim.environments import ENVIRONMENT_NAMES, load_environment
from evorobogami.study.errors import StudyError
from evorobogami.workers import start_worker_pool

if TYPE_CHECKING:
    from evorobogami.sim.simulation import Result

# The fork server imports the simulator once, so a replacement worker starts warm.
PRELOAD = ("evorobogami.sim.simulation",)


def _warm_up() -> bool:
    return True


def _load_terrains() -> None:
    """Every environment's terrain built once in the worker: a mesh takes about 0.5 s to load into DART,
    which the participant's first simulation there would otherwise wait for."""
    from evorobogami.sim.world import build_terrain

    for name in ENVIRONMENT_NAMES:
        build_terrain(load_environment(name))


def _simulate_in_worker(design: Design, env: str, duration_s: float) -> Result:
    from evorobogami.sim.simulation import simulate

    return simulate(design, env, duration_s=duration_s, record_trajectory=True)


class SimulationRunner:
    """Runs ``sim.simulate()`` in a worker process; ``await runner.simulate(design, env)`` from the app."""

    def __init__(self) -> None:
        # As with spawn, a worker imports the __main__ module: a script that uses this needs a main guard.
        self._executor = start_worker_pool(1, preload=PRELOAD)
        # The fork server is started here, before the app takes the terminal (a start inside it would fail, see
        # above); it imports the simulator on its own, and the worker it forks starts meanwhile, off this thread:
        # the first screen is not kept waiting for DART (bench/bench_startup.py). A simulation asked for before
        # the worker is up queues behind it.
        multiprocessing.forkserver.ensure_running()
        self._started = threading.Thread(target=self._start_worker, name="simulator-start", daemon=True)
        self._started.start()

    def _start_worker(self) -> None:
        self._executor.submit(_warm_up)
        self._executor.submit(_load_terrains)

    def wait_until_ready(self) -> None:
        """Block until the worker process is up and warm (a benchmark's or a test's starting line)."""
        self._started.join()
        self._executor.submit(_warm_up).result()

    async def simulate(self, design: Design, env: str, *, duration_s: float) -> Result:
        """Simulate in the worker; a crashed worker is replaced and reported as a StudyError."""
        loop = asyncio.get_running_loop()
        try:
            return await loop.run_in_executor(self._executor, _simulate_in_worker, design, env, duration_s)
        except BrokenProcessPool as exc:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = start_worker_pool(1, preload=PRELOAD)
            raise StudyError("the simulator process stopped unexpectedly; nothing was recorded, try again") from exc

    def close(self) -> None:
        self._started.join()  # its submissions go to this executor: not after it is shut down
        self._executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> SimulationRunner:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
