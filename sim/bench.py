"""Simulator benchmark: microseconds per physics step, and what the controller adds.

For the neutral robot on each environment, one 30 s evaluation is driven
exactly as ``simulate()`` drives it, with DART's ``world.step()`` timed on its
own: "raw DART" is the time inside ``world.step()``; "full" is the whole
evaluation (world building, controller, trajectory sampling, fall and
explosion checks) per step; the overhead is full over raw. Both come from the
same run, so a busy machine slows both alike.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from evorobogami.sim.design import neutral_design
from evorobogami.sim.environments import ENVIRONMENT_NAMES, load_environment
from evorobogami.sim.morphology import build_morphology
from evorobogami.sim.simulate import DURATION_S, SAMPLE_EVERY_STEPS, TIME_STEP_S, Walk
from evorobogami.sim.world import COLLISION_DETECTORS


def measure(env_name: str, physics: dict[str, str] | None = None) -> dict[str, float]:
    wall_start = time.perf_counter()
    walk = Walk(build_morphology(neutral_design()), load_environment(env_name), dt=TIME_STEP_S,
                sample_every=SAMPLE_EVERY_STEPS, physics=physics)
    total_steps = round(DURATION_S / TIME_STEP_S)
    in_step = 0.0
    for step in range(total_steps):
        walk.control()
        begin = time.perf_counter()
        walk.world.step()
        in_step += time.perf_counter() - begin
        if walk.after_step(last=step == total_steps - 1) is not None:
            break
    wall = time.perf_counter() - wall_start
    result = walk.result("completed", wall)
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
