"""Evolution benchmark: evaluations per second with 1 and 2 worker processes, and the algorithm's own cost.

    .venv/bin/python bench/bench_evolution.py [--env ground] [--evaluations 40] [--duration 30]

1. Throughput: the same batch of random genomes (seed 0), full-length
   simulations, evaluated by a process pool of 1 and of 2 workers (each pool
   warmed up first, so process start-up is not counted), and in this process.
   The results must be identical across back-ends; the speedup is 2 workers
   over 1 (target: at least 1.8x on 2 free cores). Each line also says how
   much CPU time the simulations got out of the worker count's cores (from
   each evaluation's ``cpu_seconds``): on a machine shared with other work the
   workers get less than 100% and the speedup drops with it.
2. The algorithm's own time per iteration: a MAP-Elites run whose evaluator
   returns instantly (seeded random fitness and features, so the archive fills
   up to 400 elites and the checkpoint is at its largest), timing everything
   else: parent selection, SBX and mutation, archive insertion, metrics, the
   fsynced metrics row and the atomic checkpoint, and the lineage (ids,
   parents, human-ancestry shares and the fsynced ``lineage.csv`` rows, timed
   on their own too). Reported as a share of the evaluation time of one batch
   with 2 workers (target: at most 2%).
The load average is printed before and after: other work on the machine
lowers the measured speedup.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from collections.abc import Sequence

import numpy as np

from evorobogami.evolution.evaluation import Evaluation, ProcessPoolEvaluator, SerialEvaluator
from evorobogami.evolution.lineage import Lineage
from evorobogami.evolution.operators import random_genomes
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import RunFolder


class InstantEvaluator(SerialEvaluator):
    """Seeded random evaluations at no cost: isolates the algorithm's own time."""

    description = "instant (benchmark)"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def evaluate(self, genomes: np.ndarray, env: str, duration_s: float) -> list[Evaluation]:
        return [
            Evaluation(fitness=float(self.rng.normal(0.3, 0.3)), features=tuple(self.rng.random(2)), dx=0.0, dy=0.0,
                       fell_off=False, failed=False, reason="completed", wall_seconds=0.0)
            for _ in genomes
        ]


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def throughput(env: str, count: int, duration_s: float) -> dict[str, float]:
    genomes = random_genomes(count, np.random.default_rng(0))
    rates: dict[str, float] = {}
    reference = None
    for name, make in (("1 worker", lambda: ProcessPoolEvaluator(1)), ("2 workers", lambda: ProcessPoolEvaluator(2)),
                       ("in process", SerialEvaluator)):
        with make() as evaluator:
            evaluator.evaluate(genomes[:4], env, 0.5)  # start the workers, import and JIT everything
            begin = time.perf_counter()
            results = evaluator.evaluate(genomes, env, duration_s)
            seconds = time.perf_counter() - begin
        fitness = [r.fitness for r in results]
        if reference is None:
            reference = fitness
        assert np.array_equal(np.array(fitness), np.array(reference), equal_nan=True), f"{name} differs"
        rates[name] = count / seconds
        # CPU time the simulations got over the cores they could have had: below 100% means other load.
        share = sum(r.cpu_seconds for r in results) / (seconds * evaluator.workers)
        print(f"  {name:>10}: {count} evaluations in {seconds:6.2f} s = {rates[name]:6.2f} evaluations/s "
              f"(simulations got {share:.0%} of {evaluator.workers} core{'s' if evaluator.workers > 1 else ''})")
    return rates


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
    parser.add_argument("--evaluations", type=int, default=40, help="batch size for the throughput test")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per evaluation")
    parser.add_argument("--iterations", type=int, default=200, help="iterations of the algorithm-cost run")
    parser.add_argument("--batch", type=int, default=30, help="children per iteration")
    args = parser.parse_args(argv)

    print(f"evolution benchmark ({_load()})")
    print(f"1. throughput, {args.env}, {args.duration:g} s simulations:")
    rates = throughput(args.env, args.evaluations, args.duration)
    speedup = rates["2 workers"] / rates["1 worker"]
    print(f"  speedup 2 workers / 1 worker: {speedup:.2f}x (target >= 1.8x)")
    print(f"2. algorithm's own time per iteration (batch {args.batch}):")
    cost, lineage_cost = algorithm_cost(args.env, args.iterations, args.batch)
    batch_eval_seconds = args.batch / rates["2 workers"]
    share = cost / batch_eval_seconds
    print(f"  {cost * 1e3:.2f} ms per iteration, of which the lineage {lineage_cost * 1e3:.2f} ms; one batch of "
          f"{args.batch} evaluations takes {batch_eval_seconds:.2f} s with 2 workers: {share:.2%} of the evaluation "
          f"time (target <= 2%; the lineage alone {lineage_cost / batch_eval_seconds:.2%})")
    print(f"done ({_load()})")
    return 0 if math.isfinite(share) else 1


if __name__ == "__main__":
    raise SystemExit(main())
