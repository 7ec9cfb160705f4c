"""Synthetic participants: replay scripts made by a seeded hill climber with the real simulator.

They stand in for a human study so that export and evolution can run end to
end; they are labelled synthetic everywhere (file name ``synthetic-NN.json``,
``"synthetic": true`` in the script, the capture log and the exported records).

Each synthetic participant works like the paper's participants: per
environment it starts from the neutral robot and makes a first design
(version 0) and 10 updates. For each version it tries ``proposals`` edits of
its current design "in its head" (simulated here, offline, not logged): one to
three changes of controls, where a change to a leg is often applied to every
leg, as people do. It keeps the best proposal when that beats its current
fitness; otherwise it simulates its current design again (a duplicate, as
people commit to a design). So its saved fitness never goes down.

Run once to (re)make the shipped scripts (costs about ``11 * proposals``
simulations per environment and participant)::

    .venv/bin/python -m evorobogami.study.synthetic --out data/replays --count 3 --seed 1

Each participant's climb is seeded by (seed, participant ID, environment) alone,
so ``--first 11 --count 3`` makes synthetic-11 to -13 exactly as a run of 13
would, leaving 01-10 untouched.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from evorobogami.sim.design import (
    BODY_SHAPE_IDS,
    LINK_SHAPE_IDS,
    Design,
    allele_paths,
    get_allele,
    neutral_design,
    set_allele,
)
from evorobogami.sim.parts import LEG_COUNTS, LINK_COUNTS, SCALE_RANGE
from evorobogami.sim.summary import ResultSummary
from evorobogami.study.replay import (
    ReplayScript,
    ReplayStep,
    SetStep,
    SimulateFn,
    SimulateStep,
    save_replay_script,
    simulate_summary,
)

SCALE_STEP = 0.05


def design_assignments(current: Design, target: Design) -> tuple[tuple[str, Any], ...]:
    """The ordered ``set`` assignments that turn ``current`` into ``target`` (structure first, as in allele order)."""
    assignments: list[tuple[str, Any]] = []
    design = current
    for path in allele_paths(target):
        value = get_allele(target, path)
        if path not in allele_paths(design) or get_allele(design, path) != value:
            design = set_allele(design, path, value)
            assignments.append((path, value))
    assert design == target, "allele-path diff did not reproduce the target design"
    return tuple(assignments)


def propose_edit(design: Design, rng: np.random.Generator) -> Design:
    """One to three control changes, the way a person might make them."""
    for _ in range(int(rng.integers(1, 4))):
        design = _change_one_control(design, rng)
    return design


def _change_one_control(design: Design, rng: np.random.Generator) -> Design:
    paths = allele_paths(design)
    path = paths[int(rng.integers(len(paths)))]
    leaf = path.rsplit(".", 1)[-1]
    current = get_allele(design, path)
    if leaf == "body_shape":
        value: Any = _other(BODY_SHAPE_IDS, current, rng)
    elif leaf == "num_legs":
        value = _other(LEG_COUNTS, current, rng)
    elif leaf == "mirrored_layout":
        value = not current
    elif leaf == "num_links":
        value = _other(LINK_COUNTS, current, rng)
    elif leaf == "shape":
        value = _other(LINK_SHAPE_IDS, current, rng)
    else:
        value = _nudged_scale(current, rng)
    if path.startswith("legs[") and rng.random() < 0.6:
        return _apply_to_every_leg(design, path, value)
    return set_allele(design, path, value)


def _other(choices: Sequence[Any], current: Any, rng: np.random.Generator) -> Any:
    options = [c for c in choices if c != current]
    return options[int(rng.integers(len(options)))]


def _nudged_scale(current: float, rng: np.random.Generator) -> float:
    low, high = SCALE_RANGE
    while True:
        value = round(round((current + rng.normal(0.0, 0.2)) / SCALE_STEP) * SCALE_STEP, 2)
        value = min(max(value, low), high)
        if value != current:
            return value


def _apply_to_every_leg(design: Design, path: str, value: Any) -> Design:
    suffix = path.split("]", 1)[1]  # e.g. ".links[1].length_scale"
    for leg in range(design.num_legs):
        leg_path = f"legs[{leg}]{suffix}"
        if leg_path in allele_paths(design):
            design = set_allele(design, leg_path, value)
    return design


def _score(summary: ResultSummary) -> float:
    return -math.inf if summary.fitness is None else summary.fitness


def _rng_for(seed: int, participant: str, environment: str) -> np.random.Generator:
    digest = hashlib.sha256(f"evorobogami-synthetic:{seed}:{participant}:{environment}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "big"))


def climb_environment(
    environment: str,
    rng: np.random.Generator,
    *,
    simulate_fn: SimulateFn,
    duration_s: float,
    versions: int = 11,
    proposals: int = 5,
) -> tuple[list[ReplayStep], list[float | None]]:
    """Steps for one environment (``versions`` simulate steps) and the fitness each gave."""
    steps: list[ReplayStep] = []
    fitness: list[float | None] = []
    design, score = neutral_design(), -math.inf
    for _version in range(versions):
        best_design, best_summary = design, None
        for _ in range(proposals):
            candidate = propose_edit(design, rng)
            summary = simulate_fn(candidate, environment, duration_s)
            if best_summary is None or _score(summary) > _score(best_summary):
                best_design, best_summary = candidate, summary
        assert best_summary is not None
        if _score(best_summary) > score or not fitness:
            assignments = design_assignments(design, best_design)
            if assignments:
                steps.append(SetStep(assignments=assignments))
            design, score = best_design, _score(best_summary)
            fitness.append(best_summary.fitness)
        else:
            fitness.append(fitness[-1])  # the current design again: the simulator is deterministic
        steps.append(SimulateStep())
    return steps, fitness


def generate_synthetic_script(
    participant: str,
    *,
    seed: int,
    environments: Sequence[str] = ("ground", "sine", "valley"),
    duration_s: float = 30.0,
    versions: int = 11,
    proposals: int = 5,
    simulate_fn: SimulateFn | None = None,
) -> ReplayScript:
    """A synthetic participant's whole replay script (practice: two quick tries; then each environment)."""
    simulate_fn = simulate_fn or simulate_summary
    practice = (
        SimulateStep(),
        SetStep(assignments=(("num_legs", 6),)),
        SimulateStep(),
    )
    per_env: dict[str, tuple[ReplayStep, ...]] = {}
    expected: dict[str, tuple[float | None, ...]] = {}
    for env in environments:
        steps, fitness = climb_environment(
            env, _rng_for(seed, participant, env), simulate_fn=simulate_fn, duration_s=duration_s,
            versions=versions, proposals=proposals,
        )
        per_env[env], expected[env] = tuple(steps), tuple(fitness)
    description = (
        f"SYNTHETIC participant (not a person): a seeded hill climber (seed {seed}, {proposals} simulated proposals "
        f"per version) made with study/synthetic.py; its saved fitness never decreases over the {versions - 1} updates."
    )
    return ReplayScript(
        participant=participant, synthetic=True, practice=practice, environments=per_env,
        description=description, expected_fitness=expected, expected_duration_s=duration_s,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m evorobogami.study.synthetic", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("data/replays"), help="folder for synthetic-NN.json")
    parser.add_argument("--count", type=int, default=3, help="how many participants (default: 3)")
    parser.add_argument("--first", type=int, default=1, help="number of the first participant (default: 1)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--proposals", type=int, default=5, help="simulated proposals per version (default: 5)")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default: 30)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.first < 1 or args.count < 1:
        parser.error("--first and --count must be at least 1")
    for number in range(args.first, args.first + args.count):
        participant = f"synthetic-{number:02d}"
        started = time.perf_counter()
        script = generate_synthetic_script(participant, seed=args.seed, proposals=args.proposals,
                                           duration_s=args.duration)
        path = args.out / f"{participant}.json"
        save_replay_script(script, path)
        fitness = {env: [None if f is None else round(f, 3) for f in values]
                   for env, values in script.expected_fitness.items()}
        print(f"{path}: {time.perf_counter() - started:.0f} s, fitness {fitness}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
