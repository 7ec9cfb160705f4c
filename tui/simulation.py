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
from concurrent.futures.process import BrokenProcessPool

from evorobogami.sim.design import Design
from evorobogami.sim.environments import ENVIRONMENT_NAMES, load_environment
from evorobogami.sim.simulation import Result, simulate
from evorobogami.sim.world import build_terrain
from evorobogami.study.errors import StudyError
from evorobogami.workers import start_worker_pool

# The fork server imports the simulator once, so a replacement worker starts warm.
PRELOAD = ("evorobogami.sim.simulation",)


def _warm_up() -> bool:
    return True


def _load_terrains() -> None:
    """Every environment's terrain built once in the worker: a mesh takes about 0.5 s to load into DART,
    which the participant's first simulation there would otherwise wait for."""
    for name in ENVIRONMENT_NAMES:
        build_terrain(load_environment(name))


def _simulate_in_worker(design: Design, env: str, duration_s: float) -> Result:
    return simulate(design, env, duration_s=duration_s, record_trajectory=True)


class SimulationRunner:
    """Runs ``sim.simulate`` in a worker process; ``await runner.simulate(design, env)`` from the app."""

    def __init__(self) -> None:
        # As with spawn, a worker imports the __main__ module: a script that uses this needs a main guard.
        self._executor = start_worker_pool(1, preload=PRELOAD)
        self._executor.submit(_warm_up).result()  # fork server and worker up before the app takes the terminal
        self._executor.submit(_load_terrains)  # not waited for: the app starts meanwhile, a simulation queues behind it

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
        self._executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> SimulationRunner:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
