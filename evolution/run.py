"""One MAP-Elites run: its configuration and its loop (initial population, batches of children).

The run's files (``run.json``, ``seeds.json``, ``metrics.csv``, the
checkpoints and ``archive.json``) are written and read by
``evolution.run_folder``, which describes them.

Determinism: all random draws (random genomes, parents, variation) come from
one ``numpy.random.Generator`` seeded with the run's seed, in the run's
process, in a fixed order; evaluation back-ends return results in submission
order. So a seed gives the same archive whatever the back-end or number of
workers, and a run killed at any moment and continued with ``resume=True``
(``metrics.csv`` is cut back to the checkpoint's length, the iteration in
flight is redone with the same random draws) ends with the same archive, bit
for bit, as one that was never interrupted. Resuming may also raise
``iterations`` to extend a finished run.

Nothing saved is thrown away without ``restart=True``: a folder that holds a
run's results but no usable checkpoint is refused, not started again.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from ribs.archives import GridArchive

from evorobogami.evolution.archive import (
    ArchiveMetrics,
    archive_metrics,
    archive_to_json,
    elites_by_index,
    insert,
    make_archive,
)
from evorobogami.evolution.errors import EvolutionError, RunConfigError, RunDirectoryError
from evorobogami.evolution.evaluation import Evaluator, SerialEvaluator
from evorobogami.evolution.lineage import Batch, Lineage, read_lineage_rows
from evorobogami.evolution.operators import VariationParams, VariationTrace, make_children
from evorobogami.evolution.run_folder import (  # the limits live there so the CLI checks them before pyribs loads
    MAX_BATCH,
    MAX_DURATION_S,
    MAX_ITERATIONS,
    RUN_FILE,
    Checkpoint,
    RunFolder,
    RunState,
)
from evorobogami.evolution.seeding import (
    HumanDesign,
    RunSeeds,
    Seed,
    default_cap,
    initial_population,
    load_designs,
    select_humans,
)
from evorobogami.fields import FieldTypeError, is_number, whole
from evorobogami.sim.environments import ENVIRONMENT_NAMES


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
            raise RunConfigError("env", f"'{self.env}' is not an environment (allowed: {', '.join(ENVIRONMENT_NAMES)})")
        _check_int("seed", self.seed, 0)
        _check_int("iterations", self.iterations, 0, MAX_ITERATIONS)
        _check_int("batch_size", self.batch_size, 1, MAX_BATCH)
        _check_int("initial_population", self.initial_population, 1, MAX_BATCH)
        _check_int("humans", self.humans, 0)
        if self.humans > self.initial_population:
            raise RunConfigError("humans", f"({self.humans}) is more than the initial population "
                                           f"of {self.initial_population}")
        if self.humans and not self.designs:
            raise RunConfigError("designs", f"(a design dataset) is needed to seed {self.humans} human designs")
        if self.max_per_participant is not None:
            _check_int("max_per_participant", self.max_per_participant, 1)
        if not (is_number(self.duration_s, finite=False) and 0 < self.duration_s <= MAX_DURATION_S):
            raise RunConfigError("duration_s", f"must be in (0, {MAX_DURATION_S:g}] seconds, got {self.duration_s!r}")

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
            raise RunConfigError(unknown[0], "is not a run setting")
        for key in ("env", "seed"):
            if key not in data:
                raise RunConfigError(key, "is missing")
        values = dict(data)
        if "variation" in values:
            try:
                values["variation"] = VariationParams.from_dict(values["variation"])
            except (AttributeError, TypeError, ValueError) as exc:
                raise RunConfigError("variation", f"is not a table of variation parameters ({exc})") from exc
        return RunConfig(**values)

    def differences(self, other: RunConfig) -> list[str]:
        """Keys that make ``other`` a different run (``iterations`` may grow, ``designs`` may move)."""
        mine, theirs = self.to_dict(), other.to_dict()
        return [key for key in mine if key not in ("iterations", "designs") and mine[key] != theirs[key]]


def _check_int(key: str, value: Any, minimum: int, maximum: int | None = None) -> None:
    try:
        whole(value, minimum=minimum, maximum=maximum)
    except FieldTypeError as exc:
        raise RunConfigError(key, f"must be {exc.expected}, got {value!r}") from None


def read_run_config(out_dir: str | Path) -> RunConfig:
    """The configuration of the run in ``out_dir`` (its ``run.json``)."""
    return RunFolder(out_dir).read_run()


@dataclass(frozen=True)
class RunResult:
    out_dir: Path
    config: RunConfig
    archive: GridArchive
    metrics: ArchiveMetrics
    iteration: int
    evaluations: int
    failed_evaluations: int
    notes: tuple[str, ...] = ()


# ---------------------------------------------------------------- the loop


class _Run:
    def __init__(self, config: RunConfig, folder: RunFolder, evaluator: Evaluator, progress: bool) -> None:
        self.config = config
        self.folder = folder
        self.evaluator = evaluator
        self.progress = progress
        self.session_start = time.perf_counter()
        self.wall_at_start = 0.0
        self.lineage: Lineage | None = None  # evolution.lineage: ids, parents, human-ancestry share

    def wall(self) -> float:
        return self.wall_at_start + time.perf_counter() - self.session_start

    def start(self, humans: list[HumanDesign], *, restart: bool) -> RunState:
        config = self.config
        rng = np.random.default_rng(config.seed)
        genomes, origins = initial_population(humans, config.initial_population, rng)
        if restart:
            self.folder.remove_run()
        self.folder.create()
        self.folder.write_run(config)
        self.folder.write_seeds(RunSeeds(
            env=config.env, humans=config.humans, max_per_participant=config.cap,
            population=tuple(Seed(origin=origin, genome=tuple(genome.tolist()))
                             for origin, genome in zip(origins, genomes, strict=True)),
        ))
        metrics_offset = self.folder.start_metrics()
        self.lineage = Lineage(self.folder.path)
        state = RunState(archive=make_archive(), rng=rng, iteration=0, evaluations=0, failed_evaluations=0,
                         metrics_offset=metrics_offset, wall_seconds=0.0, lineage=self.lineage.state)
        self.step(state, genomes, iteration=0, lineage=self.lineage.initial(genomes, origins))
        return state

    def step(self, state: RunState, genomes: np.ndarray, iteration: int, lineage: Batch | None = None) -> None:
        """Evaluate one batch, insert it, append its metrics row, checkpoint."""
        eval_start = time.perf_counter()
        evaluations = self.evaluator.evaluate(genomes, self.config.env, self.config.duration_s)
        eval_seconds = time.perf_counter() - eval_start
        inserted = insert(state.archive, genomes, evaluations, iteration)
        if self.lineage is not None and lineage is not None:
            self.lineage.settle(lineage, state.archive, genomes, evaluations, iteration)
        state.iteration = iteration
        state.evaluations += inserted.evaluated
        state.failed_evaluations += inserted.failed
        state.metrics_offset += self.folder.append_metrics(
            {
                "iteration": iteration,
                "evaluations": state.evaluations,
                "failed_evaluations": state.failed_evaluations,
                **archive_metrics(state.archive).to_dict(),
                "new_cells": inserted.new_cells,
                "improved_cells": inserted.improved,
                "eval_seconds": eval_seconds,
                "wall_seconds": self.wall(),
            }
        )
        state.wall_seconds = self.wall()
        self.folder.save_checkpoint(self.config, state)

    def resume(self, state: RunState) -> RunState:
        if state.iteration > self.config.iterations:
            raise RunDirectoryError(
                f"{self.folder} is already at iteration {state.iteration}; ask for at least that many iterations"
            )
        # Every row the checkpoint covers must parse: an edited one would otherwise be kept and refused later.
        self.folder.read_metrics(up_to=state.metrics_offset)
        if state.lineage is not None and state.lineage.file_offset:
            read_lineage_rows(self.folder.path, up_to=state.lineage.file_offset)
        self.folder.cut_metrics(state.metrics_offset)
        if state.lineage is not None:
            self.lineage = Lineage(self.folder.path, state.lineage)
            self.lineage.cut_file()
        self.wall_at_start = state.wall_seconds
        self.folder.write_run(self.config)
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
                batch = (self.lineage.children(state.archive, trace, children)
                         if self.lineage is not None and trace is not None else None)
                self.step(state, children, state.iteration + 1, lineage=batch)
                metrics = state.archive.stats
                best = math.nan if metrics.obj_max is None else float(metrics.obj_max)
                bar.set_postfix(coverage=f"{float(metrics.coverage):.0%}", best=f"{best:.3f}")
                bar.update(1)

    def finish(self, state: RunState, notes: tuple[str, ...]) -> RunResult:
        config = self.config
        self.folder.write_archive(
            archive_to_json(
                state.archive,
                env=config.env,
                condition=config.label,
                seed=config.seed,
                iteration=state.iteration,
                evaluations=state.evaluations,
                failed_evaluations=state.failed_evaluations,
                duration_s=config.duration_s,
            )
        )
        return RunResult(
            out_dir=self.folder.path,
            config=config,
            archive=state.archive,
            metrics=archive_metrics(state.archive),
            iteration=state.iteration,
            evaluations=state.evaluations,
            failed_evaluations=state.failed_evaluations,
            notes=notes,
        )


FolderAction = Literal["start", "restart", "resume"]
"""What ``run_map_elites`` does in a run folder: start a new run, delete one and start again, or continue one."""


def check_run_folder(
    config: RunConfig, out_dir: str | Path, *, resume: bool = False, restart: bool = False
) -> FolderAction:
    """Whether ``run_map_elites`` would "start", "restart" or "resume" in ``out_dir``; refuses what it would refuse.

    Changes nothing, so a caller can check before it starts workers.
    """
    folder = RunFolder(out_dir)
    folder.check_can_hold_a_run()
    if restart:
        return "restart"
    if not folder.has_run():
        existing = folder.existing_files()
        if existing:
            raise RunDirectoryError(f"{folder} holds run files ({', '.join(existing)}) but no {RUN_FILE}; "
                                    "choose another folder")
        return "start"
    if not resume:
        raise RunDirectoryError(f"{folder} already holds a run; pass --resume to continue it, or choose another --out")
    stored = read_run_config(folder.path)
    different = stored.differences(config)
    if different:
        key = different[0]
        raise RunDirectoryError(
            f"{folder} holds a run with {key}={stored.to_dict()[key]!r}, not {config.to_dict()[key]!r}; "
            "a resumed run must keep its settings (only --iterations may change)"
        )
    if folder.has_checkpoint():
        return "resume"
    if folder.has_results():
        raise RunDirectoryError(f"{folder} has a run but no checkpoint; move it away or pass --restart")
    return "start"  # killed during the initial population: nothing was computed yet


def _check_checkpoint_settings(folder: RunFolder, config: RunConfig, checkpoint: Checkpoint) -> None:
    """The run's settings (``run.json``, as ``config`` holds them) must be those its checkpoint was made with."""
    made_with = checkpoint.config
    different = made_with.differences(config)
    if different:
        key = different[0]
        raise RunDirectoryError(
            f"{folder.file(RUN_FILE)} says {key}={config.to_dict()[key]!r} but the checkpoint was made with "
            f"{key}={made_with.to_dict()[key]!r}; the run folder was changed (restore {RUN_FILE}, or --restart)"
        )


def run_map_elites(
    config: RunConfig,
    out_dir: str | Path,
    *,
    evaluator: Evaluator | None = None,
    resume: bool = False,
    restart: bool = False,
    progress: bool = False,
    notify: Callable[[str], None] | None = None,
    trust_pickle: bool = False,
) -> RunResult:
    """Run (``resume``: continue; ``restart``: delete and start again) MAP-Elites into ``out_dir``.

    ``notify`` receives a line for anything the user should know that is not an
    error (a damaged checkpoint replaced by the previous one); the same lines
    are in ``RunResult.notes``. ``trust_pickle``: a checkpoint of version 1 or 2
    (a pickle, which runs code when read) may be read. See the module docstring.
    """
    folder = RunFolder(out_dir)
    how = check_run_folder(config, folder.path, resume=resume, restart=restart)
    humans = []
    if how != "resume" and config.humans:  # a bad dataset fails before the run folder is made or changed
        humans = select_humans(
            load_designs(config.designs),  # type: ignore[arg-type]
            config.env, config.humans, config.cap, exclude_synthetic=config.exclude_synthetic,
        )
    folder.create()
    with folder.lock():  # one writer at a time: a second one is refused here, before it reads or writes anything
        # Again under the lock: another writer may have started or advanced the run since the first check.
        how = check_run_folder(config, folder.path, resume=resume, restart=restart)
        return _run_locked(config, folder, how, humans, evaluator=evaluator, progress=progress, notify=notify,
                           trust_pickle=trust_pickle)


def _run_locked(config: RunConfig, folder: RunFolder, how: FolderAction, humans: list[HumanDesign], *,
                evaluator: Evaluator | None, progress: bool, notify: Callable[[str], None] | None,
                trust_pickle: bool) -> RunResult:
    checkpoint = folder.load_checkpoint(trust_pickle=trust_pickle) if how == "resume" else None
    if checkpoint is not None:
        _check_checkpoint_settings(folder, config, checkpoint)
    notes = (checkpoint.note,) if checkpoint is not None and checkpoint.note else ()
    for note in notes:
        if notify is not None:
            notify(note)
    if checkpoint is None and config.humans and not humans:
        humans = select_humans(
            load_designs(config.designs),  # type: ignore[arg-type]
            config.env, config.humans, config.cap, exclude_synthetic=config.exclude_synthetic,
        )
    own_evaluator = evaluator is None
    evaluator = evaluator or SerialEvaluator()
    try:
        run = _Run(config, folder, evaluator, progress)
        state = run.start(humans, restart=how == "restart") if checkpoint is None else run.resume(checkpoint.state)
        run.iterate(state)
        return run.finish(state, notes)
    finally:
        if own_evaluator:
            evaluator.close()
