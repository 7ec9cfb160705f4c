"""Evolution benchmark: the process pool's speed-up and utilisation, old and new schedule, and the algorithm's cost.

    .venv/bin/python bench/bench_evolution.py [--env ground] [--iterations 2] [--seed 21] [--workers 1 2]

1. The evaluation pool: the same short MAP-Elites run (``evolve --env ground
   --iterations 2 --seed 21``: an initial population of 30 and 2 batches of 30,
   30 s simulations) with process pools of 1 and of 2 workers, for each schedule
   of ``ProcessPoolEvaluator`` and the old one: ``chunks`` (the old one, kept
   here as ``ChunkedPoolEvaluator``: each batch cut in order into 4 chunks per
   worker), ``in-order`` (one genome a task, in the batch's
   order) and ``longest-first`` (the default: one genome a task, most links
   first; with the largest pool only, since one worker cannot idle while work
   is left). Each pool is warmed up first (process start-up not counted). For
   each run it prints the evaluation time (the evaluation phases' wall time,
   summed), the workers' utilisation (busy time summed over the workers, each
   evaluation's wall time measured inside its worker, over workers x the
   evaluation phases' wall time; target at least 95% with 2 workers; the host's
   other load stretches both, so it hardly moves this), the CPU share the
   simulations got (CPU time over workers x wall time: other load lowers it),
   and the per-task overhead with 1 worker (evaluation time minus busy time,
   per task). Then the speed-up 2 workers over 1 per schedule, which the other
   load does move. Every run's archive and metrics must be identical.
2. The algorithm's own time per iteration: a MAP-Elites run whose evaluator
   returns instantly (seeded random fitness and features, so the archive fills
   up to 400 elites and the checkpoint is at its largest), timing everything
   else: parent selection, SBX and mutation, archive insertion, metrics, the
   fsynced metrics row and the atomic checkpoint, and the lineage (ids,
   parents, human-ancestry shares and the fsynced ``lineage.csv`` rows, timed
   on their own too). Reported as a share of the evaluation time of one batch
   with 2 workers (target: at most 2%).
The load average is printed before and after.
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from evorobogami.evolution.evaluation import (
    Evaluation,
    ProcessPoolEvaluator,
    SerialEvaluator,
    evaluate_chunk,
    expected_cost,
)
from evorobogami.evolution.lineage import Lineage
from evorobogami.evolution.operators import random_genomes
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import ARCHIVE_FILE, METRIC_COLUMNS, RunFolder
from evorobogami.sim.summary import EndReason


class InstantEvaluator(SerialEvaluator):
    """Seeded random evaluations at no cost: isolates the algorithm's own time."""

    description = "instant (benchmark)"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
        return [
            Evaluation(fitness=float(self.rng.normal(0.3, 0.3)), features=tuple(self.rng.random(2)), dx=0.0, dy=0.0,
                       reason=EndReason.COMPLETED, wall_seconds=0.0)
            for _ in genomes
        ]


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


SCHEDULE_ROWS: tuple[tuple[Schedule, str], ...] = (
    ("chunks", "old: 4 chunks per worker"),
    ("in-order", "one genome a task, in order"),
    ("longest-first", "new: one genome a task, most links first"),
)
TIMING_COLUMNS = ("eval_seconds", "wall_seconds")


@dataclass
class PoolRun:
    """What one run's evaluation phases took: wall time in this process, busy and CPU time in the workers."""

    workers: int
    schedule: Schedule
    tasks: int = 0
    evaluations: int = 0
    wall_seconds: float = 0.0
    busy_seconds: float = 0.0
    cpu_seconds: float = 0.0
    phase_utilisation: list[float] = field(default_factory=list)
    # per batch: each evaluation's busy seconds and expected cost, in the batch's order
    batches: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    @property
    def utilisation(self) -> float:
        return self.busy_seconds / (self.workers * self.wall_seconds)

    @property
    def cpu_share(self) -> float:
        return self.cpu_seconds / (self.workers * self.wall_seconds)

    @property
    def overhead_per_task(self) -> float:
        """Evaluation time nobody was busy, per task: with 1 worker, the cost of handing a task out."""
        return (self.workers * self.wall_seconds - self.busy_seconds) / self.tasks


# The pool's schedules and the old one they are measured against.
Schedule = Literal["chunks", "longest-first", "in-order"]
CHUNKS_PER_WORKER = 4


def chunk_size(genomes: int, workers: int) -> int:
    return max(1, math.ceil(genomes / (workers * CHUNKS_PER_WORKER)))


class ChunkedPoolEvaluator(ProcessPoolEvaluator):
    """The pool's schedule before 2026-12-17: each batch cut in order into about CHUNKS_PER_WORKER chunks a worker."""

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
        genomes = np.asarray(genomes, dtype=float)
        chunk = chunk_size(len(genomes), self.workers)
        chunks = [genomes[start : start + chunk] for start in range(0, len(genomes), chunk)]
        futures = [self._executor.submit(evaluate_chunk, part, env, duration_s) for part in chunks]
        return [evaluation for future in futures for evaluation in future.result()]


class _Recording(SerialEvaluator):
    """Passes each batch to ``inner`` and adds up the phase's wall time and the workers' busy and CPU time."""

    def __init__(self, inner: ProcessPoolEvaluator, record: PoolRun) -> None:
        self.inner, self.record = inner, record
        self.workers, self.description = inner.workers, inner.description

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
        begin = time.perf_counter()
        results = self.inner.evaluate(genomes, env, duration_s)
        seconds = time.perf_counter() - begin
        busy = sum(r.busy_seconds for r in results)
        record = self.record
        record.wall_seconds += seconds
        record.busy_seconds += busy
        record.cpu_seconds += sum(r.cpu_seconds for r in results)
        record.evaluations += len(results)
        if isinstance(self.inner, ChunkedPoolEvaluator):
            record.tasks += math.ceil(len(results) / chunk_size(len(results), self.workers))
        else:
            record.tasks += len(results)
        record.phase_utilisation.append(busy / (self.workers * seconds))
        record.batches.append((np.array([r.busy_seconds for r in results]),
                               np.array([expected_cost(genome) for genome in genomes])))
        return results


def pool_run(config: RunConfig, folder: Path, workers: int, schedule: Schedule) -> PoolRun:
    record = PoolRun(workers, schedule)
    pool = ChunkedPoolEvaluator(workers) if schedule == "chunks" else ProcessPoolEvaluator(workers, schedule=schedule)
    with pool:
        warm = random_genomes(2 * workers, np.random.default_rng(0))
        pool.evaluate(warm, config.env, 0.5)  # start the workers, import and JIT everything
        run_map_elites(config, folder, evaluator=_Recording(pool, record))
    return record


def _same_run(first: Path, second: Path) -> bool:
    if (first / ARCHIVE_FILE).read_bytes() != (second / ARCHIVE_FILE).read_bytes():
        return False
    a, b = RunFolder(first).read_metrics(), RunFolder(second).read_metrics()
    return all(np.array_equal(a[c], b[c], equal_nan=True) for c in METRIC_COLUMNS if c not in TIMING_COLUMNS)


def evaluation_pool(config: RunConfig, worker_counts: Sequence[int]) -> dict[tuple[int, Schedule], PoolRun]:
    """Old and new schedule with each pool size, pairs side by side; "in-order" with the largest pool only
    (with one worker it is "longest-first": a lone worker cannot idle while work is left)."""
    labels = dict(SCHEDULE_ROWS)
    plan = [(workers, schedule) for schedule in ("chunks", "longest-first") for workers in worker_counts]
    plan.append((max(worker_counts), "in-order"))
    runs: dict[tuple[int, Schedule], PoolRun] = {}
    with tempfile.TemporaryDirectory() as tmp:
        reference: Path | None = None
        for workers, schedule in plan:
            folder = Path(tmp) / f"{workers}-{schedule}"
            run = runs[workers, schedule] = pool_run(config, folder, workers, schedule)
            reference = reference or folder
            same = _same_run(reference, folder)
            print(f"  {workers} worker{'s' if workers > 1 else ' '} {schedule:>13} ({labels[schedule]}): "
                  f"{run.evaluations} evaluations in {run.wall_seconds:6.2f} s, utilisation "
                  f"{run.utilisation:6.1%} (lowest batch {min(run.phase_utilisation):.1%}), CPU share "
                  f"{run.cpu_share:.0%}, {run.tasks} tasks, {run.overhead_per_task * 1e3:.1f} ms idle a task; "
                  f"archive {'identical' if same else 'DIFFERS'}", flush=True)
            if not same:
                raise SystemExit(f"the archive of {workers} workers with {schedule} differs from the first run's")
    return runs


def pool_table(runs: dict[tuple[int, Schedule], PoolRun], worker_counts: Sequence[int]) -> None:
    one, most = min(worker_counts), max(worker_counts)
    print(f"  schedule        evaluation s ({one} / {most} workers)  speed-up  utilisation ({one} / {most})")
    for schedule, _ in SCHEDULE_ROWS:
        b = runs[most, schedule]
        a = runs.get((one, schedule), runs[one, "longest-first"])
        mark = "" if (one, schedule) in runs else f"  ({one} worker: the longest-first run)"
        print(f"  {schedule:<14}  {a.wall_seconds:8.2f} / {b.wall_seconds:6.2f}               "
              f"{a.wall_seconds / b.wall_seconds:5.2f}x   {a.utilisation:6.1%} / {b.utilisation:6.1%}{mark}")
    old, new = runs[most, "chunks"], runs[most, "longest-first"]
    print(f"  {most} workers, new over old: utilisation {old.utilisation:.1%} -> {new.utilisation:.1%} "
          f"(target >= 95%), evaluation time {new.wall_seconds / old.wall_seconds:.3f} of the old")


def _makespan(tasks: np.ndarray, workers: int) -> float:
    """When the last of ``tasks`` (seconds, in hand-out order) ends if each goes to the first free worker."""
    free = [0.0] * workers
    for seconds in tasks:
        heapq.heapreplace(free, free[0] + float(seconds))
    return max(free)


def modelled_utilisation(run: PoolRun, workers: int, orders: int = 2000) -> dict[Schedule, tuple[float, float]]:
    """Each schedule's utilisation (mean, worst 5%) over random orders of the run's measured batches."""
    rng = np.random.default_rng(0)
    shares: dict[Schedule, list[float]] = {schedule: [] for schedule, _ in SCHEDULE_ROWS}
    for busy, cost in run.batches:
        chunk = chunk_size(len(busy), workers)
        for _ in range(orders):
            order = rng.permutation(len(busy))
            seconds, ranks = busy[order], cost[order]
            hand_outs: dict[Schedule, np.ndarray] = {
                "chunks": np.add.reduceat(seconds, np.arange(0, len(seconds), chunk)),
                "in-order": seconds,
                "longest-first": seconds[np.argsort(-ranks, kind="stable")],
            }
            for schedule, tasks in hand_outs.items():
                shares[schedule].append(busy.sum() / (workers * _makespan(tasks, workers)))
    return {schedule: (float(np.mean(v)), float(np.quantile(v, 0.05))) for schedule, v in shares.items()}


class _LineageTimer:
    """Times ``Lineage.children`` and ``Lineage.settle`` (the lineage's whole per-iteration work) in place."""

    def __init__(self) -> None:
        self.seconds: list[float] = []

    def __enter__(self) -> _LineageTimer:
        self.saved = (Lineage.children, Lineage.settle)
        timer = self

        def timed(method):  # type: ignore[no-untyped-def]
            def call(*args, **kwargs):  # type: ignore[no-untyped-def]
                begin = time.perf_counter()
                try:
                    return method(*args, **kwargs)
                finally:
                    timer.seconds.append(time.perf_counter() - begin)
            return call

        Lineage.children, Lineage.settle = timed(Lineage.children), timed(Lineage.settle)  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc: object) -> None:
        Lineage.children, Lineage.settle = self.saved  # type: ignore[method-assign]


def algorithm_cost(env: str, iterations: int, batch: int) -> tuple[float, float]:
    """Seconds of the algorithm's own work per iteration (evaluations free), with a full archive, and of it
    the lineage's."""
    with tempfile.TemporaryDirectory() as folder, _LineageTimer() as timer:
        config = RunConfig(env=env, seed=1, iterations=iterations, batch_size=batch, duration_s=30.0)
        run_map_elites(config, folder, evaluator=InstantEvaluator())
        metrics = RunFolder(folder).read_metrics()
    # Per-iteration wall time minus the (instant) evaluation, over the second half: archive full by then.
    steps = np.diff(metrics["wall_seconds"]) - metrics["eval_seconds"][1:]
    half = steps[len(steps) // 2:]
    # settle of the initial population, then children + settle per iteration
    lineage = np.array(timer.seconds[1:]).reshape(-1, 2).sum(axis=1)
    print(f"  archive {int(metrics['num_elites'][-1])} elites after {iterations} iterations of {batch}")
    return float(np.median(half)), float(np.median(lineage[len(lineage) // 2:]))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="ground")
    parser.add_argument("--seed", type=int, default=21, help="seed of the pool's MAP-Elites runs")
    parser.add_argument("--iterations", type=int, default=2, help="iterations of the pool's MAP-Elites runs")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="pool sizes to compare")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per evaluation")
    parser.add_argument("--batch", type=int, default=30, help="children per iteration (and initial population)")
    parser.add_argument("--cost-iterations", type=int, default=200, help="iterations of the algorithm-cost run")
    args = parser.parse_args(argv)
    workers = sorted(set(args.workers))
    if len(workers) < 2 or workers[0] < 1:
        parser.error("--workers needs two or more pool sizes, each at least 1")

    print(f"evolution benchmark ({_load()})")
    config = RunConfig(env=args.env, seed=args.seed, iterations=args.iterations, batch_size=args.batch,
                       initial_population=args.batch, duration_s=args.duration)
    print(f"1. evaluation pool, {args.env}, seed {args.seed}, {args.batch} + {args.iterations} x {args.batch} "
          f"evaluations of {args.duration:g} s:")
    runs = evaluation_pool(config, workers)
    pool_table(runs, workers)
    source = runs[workers[-1], "longest-first"]
    model = modelled_utilisation(source, workers[-1])
    print(f"  model: the {source.evaluations} busy times of the {workers[-1]}-worker longest-first run, each batch in "
          f"2000 random orders, handed to {workers[-1]} workers: utilisation mean (worst 5% of batches) "
          + ", ".join(f"{schedule} {mean:.1%} ({low:.1%})" for schedule, (mean, low) in model.items()))
    print(f"2. algorithm's own time per iteration (batch {args.batch}):")
    cost, lineage_cost = algorithm_cost(args.env, args.cost_iterations, args.batch)
    new = runs[workers[-1], "longest-first"]
    batch_eval_seconds = args.batch * new.wall_seconds / new.evaluations
    share = cost / batch_eval_seconds
    print(f"  {cost * 1e3:.2f} ms per iteration, of which the lineage {lineage_cost * 1e3:.2f} ms; one batch of "
          f"{args.batch} evaluations takes {batch_eval_seconds:.2f} s with {workers[-1]} workers: {share:.2%} of the "
          f"evaluation time (target <= 2%; the lineage alone {lineage_cost / batch_eval_seconds:.2%})")
    print(f"done ({_load()})")
    return 0 if math.isfinite(share) else 1


if __name__ == "__main__":
    raise SystemExit(main())
