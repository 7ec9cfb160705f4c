"""Campaigns: conditions x repeats x environments of MAP-Elites runs from one TOML file.

The paper's campaign is 5 conditions (H0, H5, H15, H25, H30) x 10 repeats x 3
environments (``data/experiments/paper.toml``); ``data/experiments/default.toml``
is a small one that finishes in minutes on a laptop. Keys::

    name = "default"
    designs = "synthetic-designs.json"   # a design dataset, relative to this file
    environments = ["ground", "sine", "valley"]
    conditions = ["H0", "H5", {name = "H15", humans = 15, max_per_participant = 2},
                  {name = "H30-expert", humans = 30, max_per_participant = 3, designs = "cohort.json"}]
    repeats = 2
    seed = 2022                # the campaign's seed; each run's seed derives from it
    iterations = 10
    batch_size = 30
    initial_population = 30
    duration_s = 30.0
    exclude_synthetic = false
    workers = 2                # a local process pool ...
    dask = "tcp://host:8786"   # ... or a Dask scheduler (not both)
    parallel_runs = 1          # runs in flight at once (useful with a big Dask cluster)
    out = "runs/default"       # relative to the current folder; `experiment --out` overrides
    [variation]                # optional: crossover_probability, crossover_eta, ...

A condition "H<N>" seeds N human designs with the paper's cap per participant.
A condition table may name its own design dataset (``designs``, relative to
the campaign file), for example one synthetic cohort per skill level; the
others seed from the campaign's ``designs``.
Runs go to ``OUT/ENV/CONDITION/rep-RR``; each run's seed is derived from
(seed, environment, condition name, repeat) alone (not from the dataset), so
adding a condition or an environment leaves the other runs' seeds unchanged.
``campaign.json`` in the runs folder keeps every condition that a campaign
file has run there, in the order first run (campaigns sharing a folder, such
as one adding conditions beside another's H0, with other repeats, leave each
other's conditions listed); the analysis reads the runs themselves. On restart, finished runs
are skipped and interrupted ones resume from their checkpoint.
"""

from __future__ import annotations

import json
import re
import zlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evorobogami.evolution.errors import CampaignConfigError, EvolutionError, RunConfigError, RunDirectoryError
from evorobogami.evolution.evaluation import MAX_WORKERS, Evaluator, make_evaluator
from evorobogami.evolution.operators import VariationParams
from evorobogami.evolution.run import RunConfig, run_map_elites
from evorobogami.evolution.run_folder import CAMPAIGN_FILE, MAX_DURATION_S, RunFolder, holding_campaign_lock
from evorobogami.fields import FieldTypeError, is_number, whole
from evorobogami.files import MIB, atomic_write_text, read_user_json, read_user_toml, refuse_links
from evorobogami.sim.environments import ENVIRONMENT_NAMES

MAX_CAMPAIGN_FILE_BYTES = MIB
MAX_REPEATS = 1000  # the paper's is 10; also the most runs in flight at once
_CONDITION_NAME = re.compile(r"H(\d+)")
_KEYS = {
    "name", "designs", "environments", "conditions", "repeats", "seed", "iterations", "batch_size",
    "initial_population", "duration_s", "exclude_synthetic", "workers", "dask", "parallel_runs", "out", "variation",
}


@dataclass(frozen=True)
class Condition:
    name: str
    humans: int
    max_per_participant: int | None = None
    designs: str | None = None  # this condition's own design dataset (absolute); None: the campaign's

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {"name": self.name, "humans": self.humans,
                                "max_per_participant": self.max_per_participant}
        if self.designs is not None:  # only then, so a campaign.json without per-condition datasets is unchanged
            data["designs"] = self.designs
        return data


@dataclass(frozen=True)
class CampaignConfig:
    name: str
    environments: tuple[str, ...]
    conditions: tuple[Condition, ...]
    repeats: int
    seed: int
    # The paper's defaults live in RunConfig; a campaign only changes what its file says.
    iterations: int = RunConfig.iterations
    batch_size: int = RunConfig.batch_size
    initial_population: int = RunConfig.initial_population
    duration_s: float = RunConfig.duration_s
    designs: str | None = None
    exclude_synthetic: bool = False
    workers: int | None = None
    dask: str | None = None
    parallel_runs: int = 1
    out: str | None = None
    variation: VariationParams = field(default_factory=VariationParams)

    def run_seed(self, env: str, condition: str, repeat: int) -> int:
        """A stable seed per run: numpy's SeedSequence over the campaign seed and the run's names."""
        key = (zlib.crc32(env.encode()), zlib.crc32(condition.encode()), repeat)
        return int(np.random.SeedSequence(self.seed, spawn_key=key).generate_state(1, dtype=np.uint32)[0])

    def runs(self, out_dir: Path) -> list[tuple[RunConfig, Path]]:
        planned = []
        for env in self.environments:
            for condition in self.conditions:
                for repeat in range(1, self.repeats + 1):
                    config = RunConfig(
                        env=env,
                        seed=self.run_seed(env, condition.name, repeat),
                        iterations=self.iterations,
                        batch_size=self.batch_size,
                        initial_population=self.initial_population,
                        humans=condition.humans,
                        max_per_participant=condition.max_per_participant,
                        designs=(condition.designs or self.designs) if condition.humans else None,
                        exclude_synthetic=self.exclude_synthetic,
                        duration_s=self.duration_s,
                        condition=condition.name,
                        variation=self.variation,
                    )
                    planned.append((config, out_dir / env / condition.name / f"rep-{repeat:02d}"))
        return planned

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "environments": list(self.environments),
            "conditions": [c.to_dict() for c in self.conditions],
            "repeats": self.repeats,
            "seed": self.seed,
            "iterations": self.iterations,
            "batch_size": self.batch_size,
            "initial_population": self.initial_population,
            "duration_s": self.duration_s,
            "designs": self.designs,
            "exclude_synthetic": self.exclude_synthetic,
            "variation": self.variation.to_dict(),
        }


def _fail(path: Path, key: str, problem: str) -> CampaignConfigError:
    return CampaignConfigError(f"{path}: '{key}' {problem}")


def _whole(data: dict[str, Any], key: str, path: Path, minimum: int, default: int | None = None,
           *, maximum: int | None = None) -> int:
    value = data.get(key, default)
    if value is None:
        raise _fail(path, key, "is missing")
    try:
        return whole(value, minimum=minimum, maximum=maximum)
    except FieldTypeError as exc:
        raise _fail(path, key, f"must be {exc.expected}, got {value!r}") from None


def _parse_condition(item: Any, path: Path) -> Condition:
    """A condition entry; a table's ``designs`` is resolved against the campaign file's folder."""
    if isinstance(item, str):
        match = _CONDITION_NAME.fullmatch(item)
        if not match:
            raise _fail(path, "conditions", f"entry {item!r} is not of the form H<number> (e.g. H25) or a table")
        return Condition(name=item, humans=int(match.group(1)))
    if isinstance(item, dict):
        unknown = sorted(set(item) - {"name", "humans", "max_per_participant", "designs"})
        if unknown:
            raise _fail(path, "conditions", f"entry has an unknown key '{unknown[0]}'")
        humans = _whole(item, "humans", path, 0)
        name = item.get("name", f"H{humans}")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]+", name):
            raise _fail(path, "conditions", f"name {name!r} must be letters, digits, '-' or '_'")
        cap = item.get("max_per_participant")
        if cap is not None:
            cap = _whole(item, "max_per_participant", path, 1)
        designs = item.get("designs")
        if designs is not None:
            if not isinstance(designs, str) or not designs:
                raise _fail(path, "conditions", f"entry {name!r}: 'designs' must be a path")
            if not humans:
                raise _fail(path, "conditions", f"entry {name!r} names 'designs' but seeds no human designs")
            designs = str((path.parent / designs).resolve())
        return Condition(name=name, humans=humans, max_per_participant=cap, designs=designs)
    raise _fail(path, "conditions", f"entry {item!r} must be a string such as \"H5\" or a table")


def load_campaign(path: str | Path) -> CampaignConfig:
    """Read and check a campaign TOML file; every problem is a CampaignConfigError naming the key."""
    path = Path(path)
    data = read_user_toml(path, what="campaign config", max_bytes=MAX_CAMPAIGN_FILE_BYTES, error=CampaignConfigError)
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _fail(path, unknown[0], f"is not a campaign key (allowed: {', '.join(sorted(_KEYS))})")
    environments = data.get("environments", ["ground", "sine", "valley"])
    if not isinstance(environments, list) or not environments:
        raise _fail(path, "environments", "must be a non-empty list")
    for env in environments:
        if env not in ENVIRONMENT_NAMES:
            allowed = ", ".join(ENVIRONMENT_NAMES)
            raise _fail(path, "environments", f"has unknown environment {env!r} (allowed: {allowed})")
    raw_conditions = data.get("conditions")
    if not isinstance(raw_conditions, list) or not raw_conditions:
        raise _fail(path, "conditions", "must be a non-empty list such as [\"H0\", \"H5\"]")
    conditions = tuple(_parse_condition(item, path) for item in raw_conditions)
    names = [c.name for c in conditions]
    if len(set(names)) != len(names):
        raise _fail(path, "conditions", "has the same condition name twice")
    designs = data.get("designs")
    if designs is not None:
        if not isinstance(designs, str):
            raise _fail(path, "designs", "must be a path")
        designs = str((path.parent / designs).resolve())
    if any(c.humans and c.designs is None for c in conditions) and designs is None:
        raise _fail(path, "designs", "is needed by the conditions with human designs (or a condition's own)")
    duration = data.get("duration_s", 30.0)
    if not is_number(duration, finite=False) or not 0 < duration <= MAX_DURATION_S:
        raise _fail(path, "duration_s", f"must be in (0, {MAX_DURATION_S:g}] seconds, got {duration!r}")
    workers = data.get("workers")
    if workers is not None:
        workers = _whole(data, "workers", path, 1, maximum=MAX_WORKERS)
    dask = data.get("dask")
    if dask is not None and (not isinstance(dask, str) or not dask):
        raise _fail(path, "dask", "must be a scheduler address such as \"tcp://host:8786\"")
    if dask and workers is not None:
        raise _fail(path, "dask", "and 'workers' cannot both be set")
    variation = data.get("variation", {})
    if not isinstance(variation, dict):
        raise _fail(path, "variation", "must be a table")
    allowed_variation = set(VariationParams().to_dict())
    for key, value in variation.items():
        if key not in allowed_variation:
            allowed = ", ".join(sorted(allowed_variation))
            raise _fail(path, f"variation.{key}", f"is not a variation key (allowed: {allowed})")
        if not is_number(value, finite=False):
            raise _fail(path, f"variation.{key}", f"must be a number, got {value!r}")
    try:
        variation_params = VariationParams(**{key: float(value) for key, value in variation.items()})
    except EvolutionError as exc:
        raise _fail(path, "variation", str(exc)) from exc
    out = data.get("out")
    if out is not None and not isinstance(out, str):
        raise _fail(path, "out", "must be a path")
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        raise _fail(path, "name", "must be a string")
    exclude = data.get("exclude_synthetic", False)
    if not isinstance(exclude, bool):
        raise _fail(path, "exclude_synthetic", "must be true or false")
    config = CampaignConfig(
        name=name,
        environments=tuple(environments),
        conditions=conditions,
        repeats=_whole(data, "repeats", path, 1, maximum=MAX_REPEATS),
        seed=_whole(data, "seed", path, 0),
        iterations=_whole(data, "iterations", path, 0, 2000),
        batch_size=_whole(data, "batch_size", path, 1, 30),
        initial_population=_whole(data, "initial_population", path, 1, 30),
        duration_s=float(duration),
        designs=designs,
        exclude_synthetic=exclude,
        workers=workers,
        dask=dask,
        parallel_runs=_whole(data, "parallel_runs", path, 1, 1, maximum=MAX_REPEATS),
        out=out,
        variation=variation_params,
    )
    try:
        config.runs(Path("."))  # every run's own checks (e.g. humans > initial population)
    except RunConfigError as exc:
        raise _fail(path, exc.key, exc.problem) from exc
    return config


def campaign_record(config: CampaignConfig, out_dir: Path) -> dict[str, Any]:
    """What ``campaign.json`` holds: this campaign's settings, its conditions after those of earlier campaigns
    in the same folder that it does not name (so their order survives), and ``campaigns``, each campaign's
    name with its conditions and repeats."""
    record = config.to_dict()
    previous: dict[str, Any] = {}
    if (out_dir / CAMPAIGN_FILE).exists():
        try:
            previous = read_user_json(out_dir / CAMPAIGN_FILE, what="campaign file", max_bytes=MIB,
                                      error=EvolutionError, root=out_dir)
        except EvolutionError:
            previous = {}  # a damaged campaign.json is replaced; it holds nothing the runs do not
    if not isinstance(previous, dict):
        previous = {}
    ours = {c.name for c in config.conditions}
    earlier = [c for c in previous.get("conditions", []) if isinstance(c, dict) and c.get("name") not in ours]
    if earlier:
        record["conditions"] = earlier + record["conditions"]
    campaigns = [c for c in previous.get("campaigns", []) if isinstance(c, dict) and c.get("name") != config.name]
    if not campaigns and previous.get("name") not in (None, config.name):
        campaigns = [{"name": previous["name"], "conditions": [c.get("name") for c in previous.get("conditions", [])
                                                              if isinstance(c, dict)],
                      "repeats": previous.get("repeats")}]
    this = {"name": config.name, "conditions": [c.name for c in config.conditions], "repeats": config.repeats}
    record["campaigns"] = [*campaigns, this]
    return record


@dataclass(frozen=True)
class CampaignSummary:
    out_dir: Path
    run_dirs: tuple[Path, ...]
    skipped: int
    resumed: int
    started: int


@holding_campaign_lock  # one writer of a runs folder at once (evolution.run_folder.campaign_folder_lock)
def run_campaign(
    config: CampaignConfig,
    out_dir: str | Path,
    *,
    evaluator: Evaluator | None = None,
    progress: bool = True,
    notify: Callable[[str], None] | None = None,
    trust_pickle: bool = False,
) -> CampaignSummary:
    """Run every (environment, condition, repeat) not yet finished; see the module docstring.

    ``notify`` receives each run's notes (``run_map_elites``; they name the run's files); ``trust_pickle``
    lets an interrupted run resume from a checkpoint of version 1 or 2 (a pickle).
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)  # made, and held against a second writer, by the campaign lock (holding_campaign_lock)
    atomic_write_text(out_dir / CAMPAIGN_FILE, json.dumps(campaign_record(config, out_dir), indent=1) + "\n",
                      root=out_dir, what="the campaign file", error=EvolutionError)
    planned = config.runs(out_dir)
    for _run, path in planned:  # a link on the way to a run (ENV/CONDITION/rep-RR) would put it elsewhere
        refuse_links(path, root=out_dir, what="a run folder", error=RunDirectoryError)
    pending = [(run, path) for run, path in planned if not RunFolder(path).is_complete(run.iterations)]
    resumed = sum(1 for _, path in pending if RunFolder(path).has_run())
    own_evaluator = evaluator is None
    evaluator = evaluator or make_evaluator(workers=config.workers, dask_address=config.dask)
    try:
        with tqdm(total=len(planned), initial=len(planned) - len(pending), desc=f"campaign {config.name}",
                  unit="run", disable=not progress, dynamic_ncols=True) as bar:
            def one(item: tuple[RunConfig, Path]) -> None:
                run, path = item
                run_map_elites(run, path, evaluator=evaluator, resume=True,
                               progress=progress and config.parallel_runs == 1,
                               notify=notify, trust_pickle=trust_pickle)
                bar.update(1)

            if config.parallel_runs == 1:
                for item in pending:
                    one(item)
            else:
                with ThreadPoolExecutor(max_workers=config.parallel_runs) as pool:
                    for future in [pool.submit(one, item) for item in pending]:
                        future.result()
    finally:
        if own_evaluator:
            evaluator.close()
    return CampaignSummary(
        out_dir=out_dir,
        run_dirs=tuple(path for _, path in planned),
        skipped=len(planned) - len(pending),
        resumed=resumed,
        started=len(pending) - resumed,
    )
