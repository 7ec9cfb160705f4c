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

Skilled participants (``--skill``): the same protocol, but a participant with
a skill (``Skill``: ``SKILLS`` holds the shipped levels) weighs ``ideas``
candidate edits per update, draws each from a designer's priors with
probability ``prior`` (longer legs for rough ground, more legs for stability, a
wider body, longer link parts, every leg changed alike) and otherwise makes a
random change, judges each by an imagined walk (a ``imagine_s`` simulation, not
logged) plus a judgement error of ``noise_m`` metres, and commits the one that
looks best. Like a person it changes something every time (no design twice)
and goes back to its best design when an update turned out worse, so its
saved fitness can go down. A cohort (``--cohort N``) of such participants is
climbed, replayed headless through the study protocol into a fresh data
folder and exported as one design dataset::

    .venv/bin/python -m evorobogami.study.synthetic --skill expert --cohort 13 --seed 1 --workers 2 \
        --out data/replays/synthetic-skill --dataset data/experiments/synthetic-skill-expert.json

A saved script of the same skill, seed and duration is reused for the
environments it has, so ``--environments sine`` first and all three later
makes the same cohort as one call (docs/replication.md, "The designers' skill").
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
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
from evorobogami.sim.parts import LEG_COUNTS, LINK_COUNTS, LINK_SHAPES_CM, SCALE_RANGE
from evorobogami.sim.summary import ResultSummary
from evorobogami.study.export import Dataset
from evorobogami.study.replay import (
    ReplayScript,
    ReplayStep,
    SetStep,
    SimulateFn,
    SimulateStep,
    run_replay_headless,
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


@dataclass(frozen=True)
class Skill:
    """How a synthetic designer works: the knobs of ``skilled_climb_environment``."""

    name: str
    ideas: int  # candidate edits weighed (imagined) per version; 1: try the first idea that comes to mind
    prior: float  # chance that an idea follows the designer's priors rather than being a random change
    noise_m: float  # standard deviation of the error in judging an imagined walk, in metres
    imagine_s: float = 10.0  # how long the imagined walk is (a short simulation: cheap and a little wrong)

    def __post_init__(self) -> None:
        if self.ideas < 1 or not 0.0 <= self.prior <= 1.0 or self.noise_m < 0 or self.imagine_s <= 0:
            raise ValueError(f"bad skill {self}")

    def describe(self) -> str:
        return (f"skill '{self.name}': {self.ideas} idea(s) weighed per version, {self.prior:.0%} of them from a "
                f"designer's priors, judged by a {self.imagine_s:g} s imagined walk with a {self.noise_m:g} m error")


# The shipped levels; `expert` is the one calibrated against the paper's people (docs/replication.md).
SKILLS: dict[str, Skill] = {
    "novice": Skill("novice", ideas=1, prior=0.2, noise_m=0.0),
    "intermediate": Skill("intermediate", ideas=3, prior=0.5, noise_m=0.10),
    "expert": Skill("expert", ideas=6, prior=0.8, noise_m=0.03),
}

_ROUGH = {"sine", "valley"}


def prior_edit(design: Design, environment: str, rng: np.random.Generator) -> Design:
    """One edit a person would think of: longer legs (most on rough ground), more legs, a wider body, longer parts.

    Every leg is changed alike, as people do; an edit at its limit (6 legs, scale 1.5) falls back to a random one.
    """
    ideas = ("longer_legs", "more_legs", "wider_body", "longer_parts", "longer_body")
    weights = np.array([3.0, 2.0, 1.5, 1.5, 1.0]) if environment in _ROUGH else np.array([3.0, 1.0, 1.0, 1.5, 2.0])
    idea = ideas[int(rng.choice(len(ideas), p=weights / weights.sum()))]
    step = float(rng.choice((0.1, 0.25, 0.5)))
    high = SCALE_RANGE[1]
    edited = design
    if idea == "longer_legs":
        for path in allele_paths(design):
            if path.startswith("legs[") and path.endswith("length_scale"):
                edited = set_allele(edited, path, round(min(high, get_allele(design, path) + step), 2))
    elif idea == "more_legs":
        more = [n for n in LEG_COUNTS if n > design.num_legs]
        if more:
            edited = set_allele(design, "num_legs", more[min(len(more) - 1, int(rng.integers(2)))])
    elif idea in ("wider_body", "longer_body"):
        axis = "body_scale.y" if idea == "wider_body" else "body_scale.x"
        edited = set_allele(design, axis, round(min(high, get_allele(design, axis) + step), 2))
    else:  # a longer part in one position of every leg
        leg0 = design.legs[0]
        position = int(rng.integers(leg0.num_links))
        longer = [s for s in LINK_SHAPE_IDS if LINK_SHAPES_CM[s][2] > LINK_SHAPES_CM[leg0.links[position].shape][2]]
        if longer:
            shape = longer[int(rng.integers(len(longer)))]
            edited = _apply_to_every_leg(design, f"legs[0].links[{position}].shape", shape)
    if edited == design:
        return _change_one_control(design, rng)
    return edited


def skilled_idea(design: Design, environment: str, skill: Skill, rng: np.random.Generator) -> Design:
    """One candidate edit of ``design``: one or two of the designer's priors with probability ``skill.prior``,
    else one to three random changes (``propose_edit``)."""
    if rng.random() < skill.prior:
        for _ in range(int(rng.integers(1, 3))):
            design = prior_edit(design, environment, rng)
        return design
    return propose_edit(design, rng)


def skilled_climb_environment(
    environment: str,
    skill: Skill,
    rng: np.random.Generator,
    *,
    simulate_fn: SimulateFn,
    duration_s: float,
    versions: int = 11,
) -> tuple[list[ReplayStep], list[float | None]]:
    """Steps for one environment (``versions`` simulate steps, each of a new design) and the fitness each gave.

    Each version starts from the best design so far (the neutral robot at first), weighs ``skill.ideas``
    candidates new to this environment by an imagined walk plus judgement noise, and simulates the one that
    looks best for real.
    """
    steps: list[ReplayStep] = []
    fitness: list[float | None] = []
    tried: set[Design] = set()
    shown = base = neutral_design()
    best_score = -math.inf
    for _version in range(versions):
        candidates: list[Design] = []
        for _ in range(skill.ideas):
            for _attempt in range(20):  # people change something each time: a design already tried is rethought
                candidate = skilled_idea(base, environment, skill, rng)
                if candidate not in tried and candidate not in candidates:
                    break
            candidates.append(candidate)
        if len(candidates) == 1:
            chosen = candidates[0]
        else:
            judged = [_score(simulate_fn(c, environment, skill.imagine_s)) + rng.normal(0.0, skill.noise_m)
                      if skill.noise_m else _score(simulate_fn(c, environment, skill.imagine_s)) for c in candidates]
            chosen = candidates[int(np.argmax(judged))]
        summary = simulate_fn(chosen, environment, duration_s)
        assignments = design_assignments(shown, chosen)
        if assignments:
            steps.append(SetStep(assignments=assignments))
        steps.append(SimulateStep())
        tried.add(chosen)
        fitness.append(summary.fitness)
        shown = chosen
        if _score(summary) > best_score:
            base, best_score = chosen, _score(summary)
    return steps, fitness


def generate_skilled_script(
    participant: str,
    skill: Skill,
    *,
    seed: int,
    environments: Sequence[str] = ("ground", "sine", "valley"),
    duration_s: float = 30.0,
    versions: int = 11,
    simulate_fn: SimulateFn | None = None,
) -> ReplayScript:
    """A skilled synthetic participant's replay script (practice as ``generate_synthetic_script``'s)."""
    simulate_fn = simulate_fn or simulate_summary
    practice = (SimulateStep(), SetStep(assignments=(("num_legs", 6),)), SimulateStep())
    per_env: dict[str, tuple[ReplayStep, ...]] = {}
    expected: dict[str, tuple[float | None, ...]] = {}
    for env in environments:
        steps, fitness = skilled_climb_environment(
            env, skill, _rng_for(seed, participant, env), simulate_fn=simulate_fn, duration_s=duration_s,
            versions=versions,
        )
        per_env[env], expected[env] = tuple(steps), tuple(fitness)
    description = (
        f"SYNTHETIC participant (not a person) of {skill.describe()}; seed {seed}, made with study/synthetic.py; "
        f"{versions} designs per environment, each new, from its best so far."
    )
    return ReplayScript(
        participant=participant, synthetic=True, practice=practice, environments=per_env,
        description=description, expected_fitness=expected, expected_duration_s=duration_s,
    )


class CachedSimulator:
    """A SimulateFn that remembers each (design, environment, duration): the simulator is deterministic, so a
    replay of a climb's designs gives the climb's results without simulating them again."""

    def __init__(self, simulate_fn: SimulateFn | None = None) -> None:
        self.simulate_fn = simulate_fn or simulate_summary
        self.results: dict[tuple[Design, str, float], ResultSummary] = {}
        self.simulated = 0

    def __call__(self, design: Design, environment: str, duration_s: float) -> ResultSummary:
        key = (design, environment, float(duration_s))
        if key not in self.results:
            self.results[key] = self.simulate_fn(design, environment, duration_s)
            self.simulated += 1
        return self.results[key]


def cohort_participants(skill: Skill, count: int, first: int = 1) -> list[str]:
    """The participant IDs of a skill cohort: ``synthetic-<skill>-NN``."""
    return [f"synthetic-{skill.name}-{number:02d}" for number in range(first, first + count)]


_Results = dict[tuple[Design, str, float], ResultSummary]


def _climb_one(job: tuple[str, Skill, int, float, tuple[str, ...], ReplayScript | None]
               ) -> tuple[ReplayScript, _Results, float]:
    """One participant's script: the environments of ``earlier`` (a saved script) kept as they are, the others
    climbed (each environment's climb is seeded on its own, so this is what one climb of all would give)."""
    participant, skill, seed, duration_s, environments, earlier = job
    started = time.perf_counter()
    simulator = CachedSimulator()
    kept = dict(earlier.environments) if earlier else {}
    missing = tuple(env for env in environments if env not in kept)
    script = generate_skilled_script(participant, skill, seed=seed, duration_s=duration_s, simulate_fn=simulator,
                                     environments=missing)
    if earlier:
        steps = {env: kept[env] if env in kept else script.environments[env] for env in environments}
        expected = {env: (earlier.expected_fitness if env in kept else script.expected_fitness)[env]
                    for env in environments}
        script = dataclasses.replace(script, environments=steps, expected_fitness=expected, source=None)
    return script, simulator.results, time.perf_counter() - started


def make_cohort(
    skill: Skill,
    count: int,
    *,
    seed: int,
    replays_dir: Path,
    dataset_path: Path,
    environments: Sequence[str] = ("ground", "sine", "valley"),
    duration_s: float = 30.0,
    workers: int = 1,
    log: Any = print,
) -> Dataset:
    """Climb ``count`` participants of ``skill``, save their replay scripts in ``replays_dir``, replay them
    headless through the study protocol into a fresh data folder and export the design dataset.

    A participant's saved script made with the same skill, seed and duration is reused for the environments it
    has (so a cohort made for the Sine first gains Ground and the Valley later, the Sine unchanged). The replay
    simulates again what was not climbed in this call and checks it against the script's expected fitness; the
    designs climbed now come from the climb's simulations (the simulator is deterministic).
    """
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from evorobogami.study.config import load_config
    from evorobogami.study.export import export_dataset, write_dataset
    from evorobogami.study.replay import check_expected, load_replay_script

    environments = tuple(environments)
    jobs = []
    for participant in cohort_participants(skill, count):
        path = replays_dir / f"{participant}.json"
        earlier = load_replay_script(path) if path.exists() else None
        if earlier is not None and (earlier.description != generate_skilled_script(
                participant, skill, seed=seed, duration_s=duration_s, environments=(),
                simulate_fn=_never).description or earlier.expected_duration_s != duration_s):
            raise ValueError(f"{path} was made with another skill, seed or duration; move it away first")
        jobs.append((participant, skill, seed, duration_s, environments, earlier))
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            climbed = list(pool.map(_climb_one, jobs))
    else:
        climbed = [_climb_one(job) for job in jobs]
    replays_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="synthetic-cohort-") as data_dir:
        config = load_config(overrides={"data_dir": data_dir, "simulation_duration_s": duration_s,
                                        "environments": list(environments)})
        for script, results, seconds in climbed:
            save_replay_script(script, replays_dir / f"{script.participant}.json")
            cached = CachedSimulator()
            cached.results = dict(results)
            report = run_replay_headless(script, config, simulate_fn=cached)
            check_expected(script, config, report)
            if report.mismatches:
                raise RuntimeError(f"{script.participant}: the replay differs from the climb: {report.mismatches[0]}")
            log(f"{script.participant}: climbed in {seconds:.0f} s, replayed with {cached.simulated} simulations "
                "beyond the climb's")
        dataset = export_dataset(data_dir)
    write_dataset(dataset, dataset_path)
    return dataset


def _never(design: Design, environment: str, duration_s: float) -> ResultSummary:
    raise AssertionError("no simulation expected")


def cohort_summary(dataset: Dataset) -> str:
    """Mean and best fitness of the unique designs per environment (the paper's Table 3 human columns)."""
    parts = []
    for env, records in dataset["environments"].items():
        values = [r["fitness"] for r in records if r["fitness"] is not None]
        if values:
            parts.append(f"{env} mean {float(np.mean(values)):.3f} m, best {max(values):.3f} m ({len(values)} designs)")
    return "; ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m evorobogami.study.synthetic", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("data/replays"), help="folder for synthetic-NN.json")
    parser.add_argument("--count", type=int, default=3, help="how many participants (default: 3)")
    parser.add_argument("--first", type=int, default=1, help="number of the first participant (default: 1)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--proposals", type=int, default=5, help="simulated proposals per version (default: 5)")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default: 30)")
    parser.add_argument("--skill", choices=sorted(SKILLS), help="make a cohort of skilled participants (needs --cohort "
                        "and --dataset): synthetic-SKILL-NN.json in --out, and their exported designs")
    parser.add_argument("--cohort", type=int, help="how many skilled participants (the paper's study had 13)")
    parser.add_argument("--dataset", type=Path, help="the cohort's design dataset (the export of its replay)")
    parser.add_argument("--workers", type=int, default=1, help="processes for a cohort's climbs (default: 1)")
    parser.add_argument("--environments", nargs="+", default=["ground", "sine", "valley"],
                        choices=["ground", "sine", "valley"], help="a cohort's environments (default: all three)")
    args = parser.parse_args(argv)
    if args.first < 1 or args.count < 1:
        parser.error("--first and --count must be at least 1")
    if args.skill is not None:
        if args.cohort is None or args.cohort < 1 or args.dataset is None or args.workers < 1:
            parser.error("--skill needs --cohort N (at least 1) and --dataset FILE, and --workers at least 1")
        started = time.perf_counter()
        dataset = make_cohort(SKILLS[args.skill], args.cohort, seed=args.seed, replays_dir=args.out,
                              dataset_path=args.dataset, environments=args.environments,
                              duration_s=args.duration, workers=args.workers,
                              log=lambda line: print(line, flush=True))
        print(f"{args.dataset}: {time.perf_counter() - started:.0f} s; {cohort_summary(dataset)}", flush=True)
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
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
