"""Simulator benchmark: microseconds per physics step, and what the controller adds.

For the neutral robot on each environment, one 30 s evaluation is driven
exactly as ``simulate()`` drives it, with DART's ``world.step()`` timed on its
own: "raw DART" is the time inside ``world.step()``; "full" is the whole
evaluation (world building, controller, trajectory sampling, fall and
explosion checks) per step; the overhead is full over raw. Both come from the
same run, so a busy machine slows both alike.

The workload (``--workload``) is what MAP-Elites evaluates: the initial
population of an H0 run with seed 1 (30 uniformly random genomes, drawn as
evolution draws them) plus the neutral robot, on each task environment, with
the terrains as they were before the study's own shapes and the box terrains
(``sine-smooth`` and ``valley-wide``, collided as meshes: "old") against the
current ones ("new"), each design's old and new evaluations run back to back
so that the machine's load falls on both alike. Evaluations per core-second
count the process's CPU time, not the wall clock.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np

from evorobogami.sim.design import GENOME_LENGTH, Design, design_from_genome, neutral_design
from evorobogami.sim.environments import ENVIRONMENT_NAMES, TASK_ENVIRONMENTS, Environment, load_environment
from evorobogami.sim.morphology import build_morphology
from evorobogami.sim.simulation import DURATION_S, SAMPLE_EVERY_STEPS, TIME_STEP_S, Walk
from evorobogami.sim.summary import EndReason
from evorobogami.sim.world import COLLISION_DETECTORS

WORKLOAD_SEED = 1
WORKLOAD_RANDOM_DESIGNS = 30
# The task environments' terrains before the study's own shapes (issue 14) and box terrains (issue 12).
CONTACT_SAMPLE_EVERY = 10
OLD_TERRAINS = {"ground": "ground", "sine": "sine-smooth", "valley": "valley-wide"}


def measure(env: str, physics: dict[str, str] | None = None) -> dict[str, float]:
    wall_start = time.perf_counter()
    walk = Walk(build_morphology(neutral_design()), load_environment(env), dt=TIME_STEP_S,
                sample_every=SAMPLE_EVERY_STEPS, physics=physics)
    total_steps = round(DURATION_S / TIME_STEP_S)
    in_step = 0.0
    reason = None
    for step in range(total_steps):
        walk.control()
        begin = time.perf_counter()
        walk.world.step()
        in_step += time.perf_counter() - begin
        reason = walk.after_step(last=step == total_steps - 1)
        if reason is not None:
            break
    wall = time.perf_counter() - wall_start
    result = walk.result(reason or EndReason.COMPLETED, wall)
    return {
        "raw_us_per_step": in_step / walk.steps_done * 1e6,
        "full_us_per_step": wall / walk.steps_done * 1e6,
        "overhead_percent": (wall / in_step - 1.0) * 100.0,
        "evaluations_per_second": 1.0 / wall,
        "fitness": result.fitness,
    }


def print_physics_choices(environments: Sequence[str], repeats: int) -> None:
    """Raw DART time per step and the neutral robot's fitness for each collision detector."""
    print("collision detector (raw DART us/step, fitness):")
    for detector in COLLISION_DETECTORS:
        cells = []
        for name in environments:
            row = min((measure(name, {"detector": detector}) for _ in range(repeats)),
                      key=lambda r: r["raw_us_per_step"])
            cells.append(f"{name} {row['raw_us_per_step']:6.1f} us {row['fitness']:+.4f}")
        print(f"  {detector:<4} " + "   ".join(cells))


def print_benchmark(environments: Sequence[str] | None = None, repeats: int = 3, physics_choices: bool = False) -> None:
    names = list(environments or ENVIRONMENT_NAMES)
    print(f"neutral robot, {DURATION_S:.0f} s at dt {TIME_STEP_S} s, fastest of {repeats} runs, one core")
    print(f"{'env':<10}{'raw DART us/step':>18}{'full us/step':>14}{'overhead':>10}{'evals/s':>9}{'fitness':>9}")
    for name in names:
        row = min((measure(name) for _ in range(repeats)), key=lambda r: r["full_us_per_step"])
        print(
            f"{name:<10}{row['raw_us_per_step']:>18.1f}{row['full_us_per_step']:>14.1f}"
            f"{row['overhead_percent']:>9.1f}%{row['evaluations_per_second']:>9.2f}{row['fitness']:>9.4f}"
        )
    if physics_choices:
        print_physics_choices(names, repeats)


def workload_designs(count: int = WORKLOAD_RANDOM_DESIGNS, seed: int = WORKLOAD_SEED) -> list[Design]:
    """The neutral robot, then an H0 run's initial population (``rng.random((count, 53))``, as evolution draws it)."""
    genomes = np.random.default_rng(seed).random((count, GENOME_LENGTH))
    return [neutral_design(), *(design_from_genome(genome) for genome in genomes)]


@dataclasses.dataclass
class WorkloadFigures:
    """One terrain's totals over the workload; ``fitness[i]`` is design i's (NaN when failed)."""

    cpu_seconds: float = 0.0
    wall_seconds: float = 0.0
    step_seconds: float = 0.0
    steps: int = 0
    contacts: int = 0
    contact_samples: int = 0
    fitness: list[float] = dataclasses.field(default_factory=list)

    def add(self, design: Design, environment: Environment) -> None:
        cpu_start, wall_start = time.process_time(), time.perf_counter()
        walk = Walk(
            build_morphology(design), environment, dt=TIME_STEP_S, sample_every=SAMPLE_EVERY_STEPS, record=False
        )
        total_steps = round(DURATION_S / TIME_STEP_S)
        reason = None
        for step in range(total_steps):
            walk.control()
            begin = time.perf_counter()
            walk.world.step()
            self.step_seconds += time.perf_counter() - begin
            if step % CONTACT_SAMPLE_EVERY == 0:  # reading the contacts copies them: a few us, so not every step
                self.contacts += walk.world.getLastCollisionResult().getNumContacts()
                self.contact_samples += 1
            reason = walk.after_step(last=step == total_steps - 1)
            if reason is not None:
                break
        result = walk.result(reason or EndReason.COMPLETED, 0.0)
        self.cpu_seconds += time.process_time() - cpu_start
        self.wall_seconds += time.perf_counter() - wall_start
        self.steps += walk.steps_done
        self.fitness.append(result.fitness)

    def row(self, label: str) -> str:
        evaluations = len(self.fitness)
        random_fitness = np.asarray(self.fitness[1:])
        return (
            f"  {label:<14}{evaluations / self.cpu_seconds:>9.2f}{self.step_seconds / self.steps * 1e6:>9.1f}"
            f"{self.wall_seconds / self.steps * 1e6:>9.1f}{self.contacts / self.contact_samples:>9.2f}"
            f"{self.fitness[0]:>+10.4f}{np.nanmean(random_fitness):>+10.4f}{np.nanmax(random_fitness):>+9.4f}"
        )


def _as_mesh(environment: Environment) -> Environment:
    """The same shape, collided as its mesh instead of its boxes (what the boxes save)."""
    mesh_surface = dataclasses.replace(environment.surface, collide_as="mesh")
    return dataclasses.replace(environment, name=f"{environment.name}-as-mesh", surface=mesh_surface)


def print_workload(environments: Sequence[str] | None = None, count: int = WORKLOAD_RANDOM_DESIGNS) -> None:
    """Old against new terrains on the workload, per task environment, in one run."""
    names = [name for name in (environments or TASK_ENVIRONMENTS) if name in OLD_TERRAINS]
    designs = workload_designs(count)
    print(
        f"workload: the neutral robot + {count} random genomes (H0 initial population, seed {WORKLOAD_SEED}), "
        f"{DURATION_S:.0f} s at dt {TIME_STEP_S} s, one core; old and new run back to back per design"
    )
    print(f"  {'terrain':<14}{'evals/cs':>9}{'raw us':>9}{'full us':>9}{'contacts':>9}"
          f"{'neutral':>10}{'mean f':>10}{'best f':>9}")
    for name in names:
        new = load_environment(name)
        configurations = {f"old {OLD_TERRAINS[name]}": load_environment(OLD_TERRAINS[name]), f"new {name}": new}
        if new.boxes() is not None and new.kind == "polyline":
            configurations["new as mesh"] = _as_mesh(new)
        figures = {label: WorkloadFigures() for label in configurations}
        for design in designs:
            for label, env in configurations.items():
                figures[label].add(design, env)
        print(f"{name}:")
        for label, figure in figures.items():
            print(figure.row(label))
        old, current = figures[f"old {OLD_TERRAINS[name]}"], figures[f"new {name}"]
        speedup = (len(current.fitness) / current.cpu_seconds) / (len(old.fitness) / old.cpu_seconds)
        change = np.abs(np.asarray(current.fitness) - np.asarray(old.fitness))
        overhead = (current.wall_seconds / current.step_seconds - 1.0) * 100.0
        print(
            f"  new / old: {speedup:.2f}x evaluations per core-second; controller and bookkeeping "
            f"{overhead:.1f}% over raw DART; fitness change: neutral {change[0]:+.4f} m, "
            f"workload mean |change| {np.nanmean(change):.4f} m, largest {np.nanmax(change):.4f} m"
            + ("" if all(math.isfinite(f) for f in current.fitness) else " (some evaluations failed)")
        )
