"""Evaluation back-ends: one genome -> (fitness, features), in this process, a process pool or on Dask.

Every back-end returns the evaluations in the order of the genomes it was
given, and no randomness lives in the workers (the simulator is deterministic,
and all random draws happen in the run's process), so a run's archive is the
same whatever the back-end or the number of workers.

- ``SerialEvaluator``: this process, one genome after the other.
- ``ProcessPoolEvaluator``: ``concurrent.futures.ProcessPoolExecutor`` with
  the ``forkserver`` start method (a clean server process that has imported
  the simulator once; workers fork from it, never from a parent that holds
  threads). One genome is one task, handed out longest expected first
  (``expected_cost``: the robot's number of links): a worker takes the next
  genome as soon as it is free, so no worker idles while genomes are left, and
  the short ones that remain at the end fill the gaps. The results are put back
  in the order of the genomes. The pool comes from ``evorobogami.workers``
  (shared with the study app): its workers end when this process ends, however
  it ends.
- ``DaskEvaluator``: an existing ``dask.distributed`` scheduler
  (``tcp://HOST:8786``); one task per genome, gathered in submission order.
  Its workers need this project installed (``pip install -e .``). A worker
  lost mid-batch costs only its tasks in flight: the scheduler runs them
  again on another worker, and the batch's results are the same.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Literal, Protocol, get_args

import numpy as np

from evorobogami.evolution.errors import EvolutionError
from evorobogami.files import nan_to_none
from evorobogami.sim.summary import EndReason, EndsByReason
from evorobogami.workers import start_worker_pool

# How a process pool hands out a batch. "longest-first" (the default): one genome a task, the robots with the
# most links first; "in-order": one genome a task in the batch's order. (The schedule before 2026-12-17, the
# batch cut into chunks, lives in bench/bench_evolution.py, which measures these against it.)
Schedule = Literal["longest-first", "in-order"]
SCHEDULES: tuple[Schedule, ...] = get_args(Schedule)
DASK_CONNECT_TIMEOUT_S = 20


@dataclass(frozen=True, slots=True)
class Evaluation(EndsByReason):
    """What MAP-Elites keeps of one simulation. fitness, dx, dy in metres; NaN when ``failed``.

    ``fell_off`` and ``failed`` follow from ``reason`` (as in ``ResultSummary``), so no evaluation can hold a
    pair that disagrees with it; ``to_dict`` still writes both.
    """

    fitness: float
    features: tuple[float, float]
    dx: float
    dy: float
    reason: EndReason
    wall_seconds: float
    cpu_seconds: float = 0.0  # CPU time of the worker process for this evaluation
    busy_seconds: float = 0.0  # wall time of the whole evaluation in the worker (decoding, building, simulating)

    def to_dict(self) -> dict[str, Any]:
        """The keys in the order they always had (the two flags after dy), NaN fitness/dx/dy as null."""
        row: dict[str, Any] = nan_to_none({
            "fitness": self.fitness, "features": list(self.features), "dx": self.dx, "dy": self.dy,
            "fell_off": self.fell_off, "failed": self.failed, "reason": self.reason, "wall_seconds": self.wall_seconds,
            "cpu_seconds": self.cpu_seconds, "busy_seconds": self.busy_seconds,
        })
        return row


def evaluate_genome(genome: Sequence[float] | np.ndarray, env: str, duration_s: float) -> Evaluation:
    """Decode, measure the two features and simulate one genome (runs in a worker)."""
    from evorobogami.sim.design import design_from_genome
    from evorobogami.sim.morphology import build_morphology, features
    from evorobogami.sim.simulation import simulate

    wall_start, cpu_start = time.perf_counter(), time.process_time()
    design = design_from_genome(np.asarray(genome, dtype=float))
    morphology = build_morphology(design)
    result = simulate(morphology, env, duration_s=duration_s, record_trajectory=False)
    return Evaluation(
        fitness=float(result.fitness),
        features=features(morphology),
        dx=float(result.dx),
        dy=float(result.dy),
        reason=result.reason,
        wall_seconds=float(result.wall_seconds),
        cpu_seconds=time.process_time() - cpu_start,
        busy_seconds=time.perf_counter() - wall_start,
    )


def evaluate_chunk(genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
    return [evaluate_genome(genome, env, duration_s) for genome in genomes]


def expected_cost(genome: Sequence[float] | np.ndarray) -> int:
    """How long a genome's simulation is expected to take, as a rank: its number of leg links.

    Each link is a body and a joint in the DART world, so the constraint rows and
    contacts grow with it; on 30 random Ground robots the links and the CPU time
    of the evaluation correlate at 0.74 (0.37 s for 4 links, 0.6-1.8 s for 13-16).
    """
    from evorobogami.sim.design import design_from_genome

    return sum(leg.num_links for leg in design_from_genome(np.asarray(genome, dtype=float)).legs)


class Evaluator(Protocol):
    """Evaluates a batch of genomes, in order. A context manager; ``close`` frees its workers."""

    description: str
    workers: int

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Evaluator: ...

    def __exit__(self, *exc: object) -> None: ...


class _ClosingContext:
    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        pass


class SerialEvaluator(_ClosingContext):
    description = "this process"
    workers = 1

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
        return evaluate_chunk(np.asarray(genomes, dtype=float), env, duration_s)


class ProcessPoolEvaluator(_ClosingContext):
    """A local process pool; ``schedule`` says how a batch is handed out (see ``Schedule``)."""

    def __init__(self, workers: int, *, schedule: Schedule = "longest-first") -> None:
        if workers < 1:
            raise EvolutionError(f"the number of workers must be at least 1, got {workers}")
        if schedule not in SCHEDULES:
            raise EvolutionError(f"the schedule must be one of {', '.join(SCHEDULES)}, got {schedule!r}")
        self.workers = workers
        self.schedule = schedule
        self.description = f"process pool of {workers} worker{'s' if workers > 1 else ''}"
        self._executor = start_worker_pool(
            workers, preload=("evorobogami.sim.simulation", "evorobogami.evolution.evaluation")
        )

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
        genomes = np.asarray(genomes, dtype=float)
        if len(genomes) == 0:
            return []
        try:
            order = list(range(len(genomes)))
            if self.schedule == "longest-first":  # a stable sort: equal costs keep the batch's order
                order.sort(key=lambda index: -expected_cost(genomes[index]))
            # The executor keeps only workers + 1 tasks in its call queue and a free worker takes the next one.
            futures = {index: self._executor.submit(evaluate_genome, genomes[index], env, duration_s)
                       for index in order}
            return [futures[index].result() for index in range(len(genomes))]
        except BrokenProcessPool as exc:
            raise EvolutionError(
                "a worker process died during an evaluation (out of memory, or killed); the run's checkpoint is "
                "intact: continue it with --resume"
            ) from exc

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)


class DaskEvaluator(_ClosingContext):
    """Evaluations on a running Dask scheduler, or on a given ``distributed.Client``."""

    def __init__(self, address: str | None = None, *, client: Any = None) -> None:
        from distributed import Client

        if client is None:
            if not address:
                raise EvolutionError("a Dask cluster needs its scheduler address, such as tcp://HOST:8786")
            try:
                client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as exc:
                raise EvolutionError(f"cannot connect to the Dask scheduler at {address}: {exc}") from exc
            self._owns_client = True
        else:
            self._owns_client = False
        self._client = client
        self.workers = max(1, sum(client.nthreads().values()))
        self.description = f"Dask scheduler {client.scheduler.address} ({self.workers} worker threads)"

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
        rows = list(np.asarray(genomes, dtype=float))
        if not rows:
            return []
        from distributed.scheduler import KilledWorker

        # A worker lost mid-task (preempted, rebooted) is the scheduler's to handle: it gives the task to another
        # worker (up to its ``allowed-failures``, 3 by default, before KilledWorker). ``retries`` also re-runs a
        # task that raised on its worker (a lost connection, a full disk there); evaluations are deterministic,
        # so a task run twice gives the same result and the archive stays the same.
        futures = self._client.map(evaluate_genome, rows, env=env, duration_s=duration_s, pure=False,
                                   retries=DASK_RETRIES)
        try:
            return list(self._client.gather(futures))
        except (KilledWorker, OSError) as exc:
            raise EvolutionError(
                f"the Dask cluster lost an evaluation ({exc}); the checkpoint is intact: resume the run from it"
            ) from exc

    def close(self) -> None:
        if self._owns_client:
            self._client.close()


DASK_RETRIES = 3

# Far above any machine's cores; a process pool asked for more fails deep in the OS (a semaphore overflows).
MAX_WORKERS = 4096


def make_evaluator(*, workers: int | None = None, dask_address: str | None = None) -> Evaluator:
    """The back-end the options ask for: Dask if an address is given, else a pool of ``workers``."""
    if dask_address and workers is not None:
        raise EvolutionError("give either a number of workers or a Dask scheduler address, not both")
    if dask_address:
        return DaskEvaluator(dask_address)
    count = default_workers() if workers is None else workers
    if not 1 <= count <= MAX_WORKERS:
        raise EvolutionError(f"the number of workers must be in [1, {MAX_WORKERS}], got {count}")
    if count == 1:
        return SerialEvaluator()
    return ProcessPoolEvaluator(count)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
