"""One MAP-Elites run: initial population, batches of children, metrics, checkpoints, the final archive.

A run lives in one folder:

- ``run.json``: the run's configuration (written first).
- ``seeds.json``: the initial population, human designs first (participant,
  version, recorded fitness) then random genomes.
- ``metrics.csv``: one row per iteration (0 = the initial population), appended
  and flushed as it happens: ``METRIC_COLUMNS``.
- ``checkpoint.pkl``: after every iteration, written atomically (a temporary
  file, fsync, ``os.replace``): the pyribs archive object itself, the numpy
  generator's state (the run's only random state, see ``evolution.operators``),
  the iteration, the counters and the length of ``metrics.csv`` at that point.
- ``lineage.csv``: every evaluated design's id, parents, operator and
  human-ancestry share (``evolution.lineage``), cut back with ``metrics.csv``.
- ``archive.json``: when the run reaches its last iteration, every elite's
  cell, fitness, features, genome and design JSON (``evolution.archive``).

Determinism: all random draws (random genomes, parents, variation) come from
one ``numpy.random.Generator`` seeded with the run's seed, in the run's
process, in a fixed order; evaluation back-ends return results in submission
order. So a seed gives the same archive whatever the back-end or number of
workers, and a run killed at any moment and continued with ``resume=True``
(``metrics.csv`` is cut back to the checkpoint's length, the iteration in
flight is redone with the same random draws) ends with the same archive, bit
for bit, as one that was never interrupted. Resuming may also raise
``iterations`` to extend a finished run.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from evorobogami.evolution.archive import (
    ArchiveMetrics,
    archive_metrics,
    archive_to_json,
    elites_by_index,
    insert,
    make_archive,
)
from evorobogami.evolution.errors import EvolutionError, RunDirectoryError
from evorobogami.evolution.evaluation import Evaluator, SerialEvaluator
from evorobogami.evolution.lineage import Batch, Lineage, LineageState
from evorobogami.evolution.operators import VariationParams, VariationTrace, make_children
from evorobogami.evolution.seeding import default_cap, initial_population, load_designs, select_humans
from evorobogami.sim.environments import ENVIRONMENT_NAMES
from ribs.archives import GridArchive

RUN_FILE = "run.json"
SEEDS_FILE = "seeds.json"
METRICS_FILE = "metrics.csv"
CHECKPOINT_FILE = "checkpoint.pkl"
ARCHIVE_FILE = "archive.json"
RUN_FORMAT = "evorobogami-run"
CHECKPOINT_FORMAT = "evorobogami-checkpoint"
FORMAT_VERSION = 1
MAX_DURATION_S = 600.0

METRIC_COLUMNS = (
    "iteration",
    "evaluations",
    "failed_evaluations",
    "num_elites",
    "coverage",
    "qd_score",
    "mean_fitness",
    "best_fitness",
    "elite_mean_fitness",
    "new_cells",
    "improved_cells",
    "eval_seconds",
    "wall_seconds",
)


@dataclass(frozen=True)
class RunConfig:
    """A run's parameters; the defaults are the paper's (Table "MAP-Elites Parameters")."""

    env: str
    seed: int
    iterations: int = 2000
    batch_size: int = 30
    initial_population: int = 30
    humans: int = 0
    max_per_participant: int | None = None  # None: the paper's cap for ``humans``
    designs: str | None = None
    exclude_synthetic: bool = False
    duration_s: float = 30.0
    condition: str = ""  # a label such as "H25"; "" means f"H{humans}"
    variation: VariationParams = field(default_factory=VariationParams)

    def __post_init__(self) -> None:
        if self.env not in ENVIRONMENT_NAMES:
            raise EvolutionError(f"unknown environment '{self.env}' (allowed: {', '.join(ENVIRONMENT_NAMES)})")
        _check_int("seed", self.seed, 0)
        _check_int("iterations", self.iterations, 0)
        _check_int("batch", self.batch_size, 1)
        _check_int("initial population", self.initial_population, 1)
        _check_int("humans", self.humans, 0)
        if self.humans > self.initial_population:
            raise EvolutionError(
                f"--humans {self.humans} is more than the initial population of {self.initial_population}"
            )
        if self.humans and not self.designs:
            raise EvolutionError(f"--humans {self.humans} needs --designs (a design dataset)")
        if self.max_per_participant is not None:
            _check_int("max per participant", self.max_per_participant, 1)
        if not (isinstance(self.duration_s, int | float) and 0 < self.duration_s <= MAX_DURATION_S):
            raise EvolutionError(f"--duration must be in (0, {MAX_DURATION_S:g}] seconds, got {self.duration_s}")

    @property
    def label(self) -> str:
        return self.condition or f"H{self.humans}"

    @property
    def cap(self) -> int:
        return default_cap(self.humans) if self.max_per_participant is None else self.max_per_participant

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["variation"] = self.variation.to_dict()
        return data

    @staticmethod
    def from_dict(data: dict[str, Any]) -> RunConfig:
        known = {f.name for f in dataclasses.fields(RunConfig)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise RunDirectoryError(f"run configuration has an unknown key '{unknown[0]}'")
        values = dict(data)
        if "variation" in values:
            values["variation"] = VariationParams.from_dict(values["variation"])
        try:
            return RunConfig(**values)
        except TypeError as exc:
            raise RunDirectoryError(f"run configuration is incomplete: {exc}") from exc

    def differences(self, other: RunConfig) -> list[str]:
        """Keys that make ``other`` a different run (``iterations`` may grow, ``designs`` may move)."""
        mine, theirs = self.to_dict(), other.to_dict()
        return [key for key in mine if key not in ("iterations", "designs") and mine[key] != theirs[key]]


def _check_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise EvolutionError(f"{name} must be a whole number of at least {minimum}, got {value}")


@dataclass
class RunState:
    archive: GridArchive
    rng: np.random.Generator
    iteration: int
    evaluations: int
    failed_evaluations: int
    metrics_offset: int
    wall_seconds: float
    lineage: LineageState | None = None  # None: a checkpoint from before lineage was recorded


@dataclass(frozen=True)
class RunResult:
    out_dir: Path
    config: RunConfig
    archive: GridArchive
    metrics: ArchiveMetrics
    iteration: int
    evaluations: int
    failed_evaluations: int


# ---------------------------------------------------------------- files


def _write_atomic(path: Path, data: bytes) -> None:
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def json_safe(value: Any) -> Any:
    """NaN and infinities become null, so the files are strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(item) for item in value]
    return value


def _write_json(path: Path, document: dict[str, Any]) -> None:
    _write_atomic(path, (json.dumps(json_safe(document), indent=1) + "\n").encode("utf-8"))


def read_run_config(out_dir: Path) -> RunConfig:
    path = Path(out_dir) / RUN_FILE
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RunDirectoryError(f"cannot read {path}: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise RunDirectoryError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(document, dict) or document.get("format") != RUN_FORMAT:
        raise RunDirectoryError(f"{path}: not an evolution run file")
    return RunConfig.from_dict(document["config"])


def is_complete(out_dir: Path, iterations: int | None = None) -> bool:
    """Whether the folder holds a finished run (of at least ``iterations`` iterations)."""
    path = Path(out_dir) / ARCHIVE_FILE
    if not path.exists():
        return False
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    return iterations is None or int(document.get("iteration", -1)) >= iterations


def _save_checkpoint(out_dir: Path, config: RunConfig, state: RunState) -> None:
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": FORMAT_VERSION,
        "config": config.to_dict(),
        "iteration": state.iteration,
        "evaluations": state.evaluations,
        "failed_evaluations": state.failed_evaluations,
        "metrics_offset": state.metrics_offset,
        "wall_seconds": state.wall_seconds,
        "rng_state": state.rng.bit_generator.state,
        "archive": state.archive,
        "lineage": state.lineage,
    }
    _write_atomic(out_dir / CHECKPOINT_FILE, pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))


def _load_checkpoint(out_dir: Path) -> RunState:
    path = out_dir / CHECKPOINT_FILE
    try:
        payload = pickle.loads(path.read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise RunDirectoryError(f"{path}: damaged checkpoint ({exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise RunDirectoryError(f"{path}: not an evolution checkpoint")
    rng = np.random.default_rng()
    rng.bit_generator.state = payload["rng_state"]
    return RunState(
        archive=payload["archive"],
        rng=rng,
        iteration=int(payload["iteration"]),
        evaluations=int(payload["evaluations"]),
        failed_evaluations=int(payload["failed_evaluations"]),
        metrics_offset=int(payload["metrics_offset"]),
        wall_seconds=float(payload["wall_seconds"]),
        lineage=payload.get("lineage"),
    )


def _metrics_header() -> bytes:
    return (",".join(METRIC_COLUMNS) + "\n").encode()


def _metrics_row(values: dict[str, Any]) -> bytes:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow([_format_cell(values[column]) for column in METRIC_COLUMNS])
    return buffer.getvalue().encode()


def _format_cell(value: Any) -> str:
    # repr() of a float is the shortest string that reads back to the same bits.
    return repr(float(value)) if isinstance(value, float) else str(value)


def read_metrics(out_dir: Path) -> dict[str, np.ndarray]:
    """``metrics.csv`` as one float array per column."""
    path = Path(out_dir) / METRICS_FILE
    try:
        with open(path, encoding="utf-8", newline="") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as exc:
        raise RunDirectoryError(f"cannot read {path}: {exc.strerror or exc}") from exc
    try:
        return {column: np.array([float(row[column]) for row in rows]) for column in METRIC_COLUMNS}
    except (KeyError, TypeError, ValueError) as exc:
        raise RunDirectoryError(f"{path}: malformed metrics ({exc})") from exc


# ---------------------------------------------------------------- the loop


class _Run:
    def __init__(self, config: RunConfig, out_dir: Path, evaluator: Evaluator, progress: bool) -> None:
        self.config = config
        self.out_dir = out_dir
        self.evaluator = evaluator
        self.progress = progress
        self.session_start = time.perf_counter()
        self.wall_at_start = 0.0
        self.lineage: Lineage | None = None  # evolution.lineage: ids, parents, human-ancestry share

    def wall(self) -> float:
        return self.wall_at_start + time.perf_counter() - self.session_start

    def start(self) -> RunState:
        config = self.config
        humans = []
        if config.humans:  # a bad dataset fails before the run folder is made
            designs = load_designs(config.designs)  # type: ignore[arg-type]
            humans = select_humans(
                designs, config.env, config.humans, config.cap, exclude_synthetic=config.exclude_synthetic
            )
        rng = np.random.default_rng(config.seed)
        genomes, origins = initial_population(humans, config.initial_population, rng)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        _write_json(self.out_dir / RUN_FILE, {"format": RUN_FORMAT, "format_version": FORMAT_VERSION,
                                              "config": config.to_dict()})
        _write_json(
            self.out_dir / SEEDS_FILE,
            {"env": config.env, "humans": config.humans, "max_per_participant": config.cap,
             "population": [{**origin, "genome": genome.tolist()} for origin, genome in zip(origins, genomes,
                                                                                           strict=True)]},
        )
        (self.out_dir / METRICS_FILE).write_bytes(_metrics_header())
        self.lineage = Lineage(self.out_dir)
        self.lineage.start_file()
        state = RunState(make_archive(), rng, 0, 0, 0, len(_metrics_header()), 0.0, self.lineage.state)
        self.step(state, genomes, iteration=0, lineage=self.lineage.initial(genomes, origins))
        return state

    def step(self, state: RunState, genomes: np.ndarray, iteration: int, lineage: Batch | None = None) -> None:
        eval_start = time.perf_counter()
        evaluations = self.evaluator.evaluate(genomes, self.config.env, self.config.duration_s)
        eval_seconds = time.perf_counter() - eval_start
        inserted = insert(state.archive, genomes, evaluations, iteration)
        if self.lineage is not None and lineage is not None:
            self.lineage.settle(lineage, state.archive, genomes, evaluations, iteration)
        state.iteration = iteration
        state.evaluations += inserted.evaluated
        state.failed_evaluations += inserted.failed
        metrics = archive_metrics(state.archive)
        row = _metrics_row(
            {
                "iteration": iteration,
                "evaluations": state.evaluations,
                "failed_evaluations": state.failed_evaluations,
                **metrics.to_dict(),
                "new_cells": inserted.new_cells,
                "improved_cells": inserted.improved,
                "eval_seconds": eval_seconds,
                "wall_seconds": self.wall(),
            }
        )
        with open(self.out_dir / METRICS_FILE, "ab") as handle:
            handle.write(row)
            handle.flush()
            os.fsync(handle.fileno())
        state.metrics_offset += len(row)
        state.wall_seconds = self.wall()
        _save_checkpoint(self.out_dir, self.config, state)

    def resume(self) -> RunState:
        state = _load_checkpoint(self.out_dir)
        if state.iteration > self.config.iterations:
            raise RunDirectoryError(
                f"{self.out_dir} is already at iteration {state.iteration}; ask for at least that many iterations"
            )
        metrics = self.out_dir / METRICS_FILE
        if not metrics.exists() or metrics.stat().st_size < state.metrics_offset:
            raise RunDirectoryError(f"{metrics} is shorter than its checkpoint says; the run folder was changed")
        os.truncate(metrics, state.metrics_offset)
        if state.lineage is not None:
            self.lineage = Lineage(self.out_dir, state.lineage)
            self.lineage.cut_file()
        self.wall_at_start = state.wall_seconds
        _write_json(self.out_dir / RUN_FILE, {"format": RUN_FORMAT, "format_version": FORMAT_VERSION,
                                              "config": self.config.to_dict()})
        return state

    def iterate(self, state: RunState) -> None:
        from tqdm import tqdm

        config = self.config
        with tqdm(
            total=config.iterations,
            initial=state.iteration,
            desc=f"{config.env} {config.label} seed {config.seed}",
            unit="it",
            disable=not self.progress,
            dynamic_ncols=True,
        ) as bar:
            while state.iteration < config.iterations:
                if len(state.archive) == 0:
                    raise EvolutionError(f"all {state.evaluations} evaluations so far failed; nothing to vary")
                parents = elites_by_index(state.archive)["solution"]
                trace = VariationTrace() if self.lineage is not None else None
                children = make_children(parents, config.batch_size, state.rng, config.variation, trace=trace)
                batch = self.lineage.children(state.archive, trace, children) if trace is not None else None
                self.step(state, children, state.iteration + 1, lineage=batch)
                metrics = state.archive.stats
                bar.set_postfix(coverage=f"{float(metrics.coverage):.0%}", best=f"{float(metrics.obj_max):.3f}")
                bar.update(1)

    def finish(self, state: RunState) -> RunResult:
        config = self.config
        document = archive_to_json(
            state.archive,
            env=config.env,
            condition=config.label,
            seed=config.seed,
            iteration=state.iteration,
            evaluations=state.evaluations,
            failed_evaluations=state.failed_evaluations,
            duration_s=config.duration_s,
        )
        _write_json(self.out_dir / ARCHIVE_FILE, document)
        return RunResult(
            out_dir=self.out_dir,
            config=config,
            archive=state.archive,
            metrics=archive_metrics(state.archive),
            iteration=state.iteration,
            evaluations=state.evaluations,
            failed_evaluations=state.failed_evaluations,
        )


def run_map_elites(
    config: RunConfig,
    out_dir: str | Path,
    *,
    evaluator: Evaluator | None = None,
    resume: bool = False,
    progress: bool = False,
) -> RunResult:
    """Run (or, with ``resume``, continue) MAP-Elites into ``out_dir``; see the module docstring."""
    out_dir = Path(out_dir)
    has_run = (out_dir / RUN_FILE).exists()
    if has_run and not resume:
        raise RunDirectoryError(f"{out_dir} already holds a run; pass --resume to continue it, or choose another --out")
    if not has_run and any((out_dir / name).exists() for name in (METRICS_FILE, CHECKPOINT_FILE, ARCHIVE_FILE)):
        raise RunDirectoryError(f"{out_dir} holds run files but no {RUN_FILE}; choose another --out")
    if has_run:
        stored = read_run_config(out_dir)
        different = stored.differences(config)
        if different:
            key = different[0]
            raise RunDirectoryError(
                f"{out_dir} holds a run with {key}={stored.to_dict()[key]!r}, not {config.to_dict()[key]!r}; "
                "a resumed run must keep its settings (only --iterations may change)"
            )
    own_evaluator = evaluator is None
    evaluator = evaluator or SerialEvaluator()
    try:
        run = _Run(config, out_dir, evaluator, progress)
        state = run.resume() if has_run and (out_dir / CHECKPOINT_FILE).exists() else run.start()
        run.iterate(state)
        return run.finish(state)
    finally:
        if own_evaluator:
            evaluator.close()
