"""The MAP-Elites archive: a pyribs ``GridArchive`` of 20 x 20 cells over the two design features.

Features (``sim.morphology.features``), both normalised to [0, 1] and clamped:
the body's length along x over [5, 23] cm (``BODY_LENGTH_RANGE_CM``) and the
population standard deviation of the leg lengths over [0, 10] cm
(``LEG_LENGTH_STD_RANGE_CM``). Cell (i, j): i along body length, j along
leg-length spread; pyribs' integer index is ``i * 20 + j``.

Insertion (pyribs' own rule, the paper's): a child enters an empty cell, or
replaces the elite of an occupied cell when its fitness is strictly higher;
of several children landing in one cell in the same batch only the fittest is
considered (the first of them on a tie).

Failed evaluations (the simulation blew up, fitness NaN) are discarded, never
inserted, as the reference implementation discarded invalid robots; they are
counted in the metrics (``failed_evaluations``).

QD-score offset: ``QD_SCORE_OFFSET_M = -2`` m, subtracted from every elite's
fitness before summing (pyribs' ``qd_score_offset``), so an elite always adds
to the score. Fitness is bounded below by the platforms: a robot walking
backwards falls off the back edge at most about 0.5 m (plus its own size)
behind its start, and drifts sideways at most about half the platform's width
(1 m on Ground), which costs 0.5 |dy|; -2 m is below anything reachable on
Ground, Sine and Valley. The same offset makes reliability and precision
(``evolution.analysis``) ratios of positive numbers.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from ribs.archives import AddStatus, GridArchive

from evorobogami.evolution.evaluation import Evaluation
from evorobogami.evolution.run_folder import ARCHIVE_FORMAT, ARCHIVE_FORMAT_VERSION
from evorobogami.fields import is_number, is_whole
from evorobogami.sim.design import GENOME_LENGTH, design_from_genome, design_to_dict
from evorobogami.sim.morphology import BODY_LENGTH_RANGE_CM, LEG_LENGTH_STD_RANGE_CM

ARCHIVE_DIMS = (20, 20)
FEATURE_RANGES = ((0.0, 1.0), (0.0, 1.0))
FEATURE_NAMES = ("body_length", "leg_length_std")
FEATURE_RANGES_CM = (BODY_LENGTH_RANGE_CM, LEG_LENGTH_STD_RANGE_CM)
QD_SCORE_OFFSET_M = -2.0
ELITE_FRACTION = 0.1


def make_archive() -> GridArchive:
    return GridArchive(
        solution_dim=GENOME_LENGTH,
        dims=ARCHIVE_DIMS,
        ranges=FEATURE_RANGES,
        qd_score_offset=QD_SCORE_OFFSET_M,
        seed=0,
        extra_fields={
            "dx": ((), np.float64),
            "dy": ((), np.float64),
            "fell_off": ((), np.bool_),
            "iteration": ((), np.int32),
        },
    )


@dataclass(frozen=True)
class Insertion:
    """What one batch did to the archive."""

    evaluated: int
    failed: int
    improved: int  # children that replaced an elite
    new_cells: int  # children that filled an empty cell


def insert(archive: GridArchive, genomes: np.ndarray, evaluations: list[Evaluation], iteration: int) -> Insertion:
    """Add a batch of evaluated genomes; failed evaluations are discarded."""
    if len(genomes) != len(evaluations):
        raise ValueError(f"{len(genomes)} genomes but {len(evaluations)} evaluations")
    keep = np.array([not e.failed and math.isfinite(e.fitness) for e in evaluations], dtype=bool)
    failed = int((~keep).sum())
    if not keep.any():
        return Insertion(evaluated=len(evaluations), failed=failed, improved=0, new_cells=0)
    kept = [e for e, ok in zip(evaluations, keep, strict=True) if ok]
    info = archive.add(
        solution=np.asarray(genomes, dtype=float)[keep],
        objective=np.array([e.fitness for e in kept]),
        measures=np.array([e.features for e in kept]),
        dx=np.array([e.dx for e in kept]),
        dy=np.array([e.dy for e in kept]),
        fell_off=np.array([e.fell_off for e in kept]),
        iteration=np.full(len(kept), iteration, dtype=np.int32),
    )
    status = np.asarray(info["status"])
    # pyribs gives every child that beat its cell's previous state a status; count cells, not children.
    cells = archive.index_of(np.array([e.features for e in kept]))
    return Insertion(
        evaluated=len(evaluations),
        failed=failed,
        improved=len(np.unique(cells[status == AddStatus.IMPROVE_EXISTING])),
        new_cells=len(np.unique(cells[status == AddStatus.NEW])),
    )


def elites_by_index(archive: GridArchive) -> dict[str, np.ndarray]:
    """The archive's contents, one row per elite, ordered by cell index (independent of insertion history)."""
    data = archive.data()
    order = np.argsort(data["index"], kind="stable")
    return {name: np.asarray(values)[order] for name, values in data.items()}


@dataclass(frozen=True)
class ArchiveMetrics:
    """Coverage in [0, 1]; QD-score in metres (offset -2 m per elite); fitness in metres (NaN if empty)."""

    num_elites: int
    coverage: float
    qd_score: float
    mean_fitness: float
    best_fitness: float
    elite_mean_fitness: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def elite_mean(objectives: np.ndarray, fraction: float = ELITE_FRACTION) -> float:
    """Mean fitness of the top ``fraction`` of the elites (at least one), NaN for none."""
    if len(objectives) == 0:
        return math.nan
    count = max(1, math.ceil(fraction * len(objectives)))
    return float(np.sort(objectives)[::-1][:count].mean())


def archive_metrics(archive: GridArchive) -> ArchiveMetrics:
    stats = archive.stats
    objectives = archive.data("objective")
    empty = stats.num_elites == 0
    return ArchiveMetrics(
        num_elites=int(stats.num_elites),
        coverage=float(stats.coverage),
        qd_score=float(stats.qd_score),
        mean_fitness=math.nan if empty or stats.obj_mean is None else float(stats.obj_mean),
        best_fitness=math.nan if empty or stats.obj_max is None else float(stats.obj_max),
        elite_mean_fitness=elite_mean(np.asarray(objectives)),
    )


def cell_of(index: int) -> tuple[int, int]:
    i, j = np.unravel_index(int(index), ARCHIVE_DIMS)
    return int(i), int(j)


def archive_to_json(archive: GridArchive, **header: Any) -> dict[str, Any]:
    """Every elite with its cell, fitness, features, genome and design JSON (re-simulate or render any)."""
    elites = elites_by_index(archive)
    records = []
    for row in range(len(elites["index"])):
        genome = elites["solution"][row]
        records.append(
            {
                "index": int(elites["index"][row]),
                "cell": list(cell_of(elites["index"][row])),
                "fitness": float(elites["objective"][row]),
                "features": [float(v) for v in elites["measures"][row]],
                "dx": float(elites["dx"][row]),
                "dy": float(elites["dy"][row]),
                "fell_off": bool(elites["fell_off"][row]),
                "iteration": int(elites["iteration"][row]),
                "genome": [float(v) for v in genome],
                "design": design_to_dict(design_from_genome(genome)),
            }
        )
    return {
        "format": ARCHIVE_FORMAT,
        "format_version": ARCHIVE_FORMAT_VERSION,
        **header,
        "dims": list(ARCHIVE_DIMS),
        "feature_names": list(FEATURE_NAMES),
        "feature_ranges": [list(r) for r in FEATURE_RANGES],
        "feature_ranges_cm": [list(r) for r in FEATURE_RANGES_CM],
        "qd_score_offset": QD_SCORE_OFFSET_M,
        "metrics": archive_metrics(archive).to_dict(),
        "elites": records,
    }


@dataclass(frozen=True)
class FinalElite:
    """One elite of a final archive (``archive.json``): its cell, fitness (m), features and genome as numbers."""

    cell: tuple[int, int]
    fitness: float
    features: tuple[float, ...]
    genome: tuple[float, ...]
    design: dict[str, Any]  # the design's JSON form (``sim.design.design_to_dict``), read with design_from_dict


@dataclass(frozen=True)
class FinalArchive:
    """What the analysis reads of ``archive.json``; ``iteration`` None in a file written before it was kept."""

    elites: tuple[FinalElite, ...]
    iteration: int | None = None


class FinalArchiveError(ValueError):
    """A document that is not an ``archive_to_json`` one; the message says what, in one line."""


def read_final_archive(document: Any) -> FinalArchive:
    """The final archive an ``archive_to_json`` document holds; FinalArchiveError naming what does not fit.

    The analysis reads a final archive handed over with a run folder: each elite's cell must lie in the grid
    and its numbers be numbers, so a hand-edited file is refused by name instead of failing deep in a plot.
    """
    if not isinstance(document, dict):
        raise FinalArchiveError("not a JSON object")
    if document.get("dims", list(ARCHIVE_DIMS)) != list(ARCHIVE_DIMS):
        raise FinalArchiveError(f"'dims' is {document.get('dims')!r}, not {list(ARCHIVE_DIMS)}")
    elites = document.get("elites")
    if not isinstance(elites, list):
        raise FinalArchiveError(f"'elites' is {type(elites).__name__}, not a list")
    read = tuple(_final_elite(elite, f"elite {number}") for number, elite in enumerate(elites))
    iteration = document.get("iteration")
    if "iteration" in document and not is_whole(iteration):
        raise FinalArchiveError(f"'iteration' {iteration!r} is not a whole number")
    return FinalArchive(elites=read, iteration=iteration)


def _final_elite(elite: Any, where: str) -> FinalElite:
    if not isinstance(elite, dict):
        raise FinalArchiveError(f"{where} is not a JSON object")
    cell = elite.get("cell")
    if not (isinstance(cell, list) and len(cell) == len(ARCHIVE_DIMS)
            and all(is_whole(c) and 0 <= c < d for c, d in zip(cell, ARCHIVE_DIMS, strict=True))):
        raise FinalArchiveError(f"{where}: 'cell' {cell!r} is not a cell of the {ARCHIVE_DIMS[0]}x{ARCHIVE_DIMS[1]} "
                                "grid")
    fitness = elite.get("fitness")
    if not is_number(fitness, finite=False):
        raise FinalArchiveError(f"{where}: 'fitness' {fitness!r} is not a number")
    numbers = {}
    for key in ("features", "genome"):
        values = elite.get(key)
        if not (isinstance(values, list) and all(is_number(v, finite=False) for v in values)):
            raise FinalArchiveError(f"{where}: '{key}' is not a list of numbers")
        numbers[key] = tuple(float(v) for v in values)
    design = elite.get("design")
    if not isinstance(design, dict):
        raise FinalArchiveError(f"{where}: 'design' is not a JSON object")
    return FinalElite(cell=(cell[0], cell[1]), fitness=float(fitness), features=numbers["features"],
                      genome=numbers["genome"], design=design)


def fitness_grid(archive: FinalArchive) -> np.ndarray:
    """(20, 20) fitness per cell of a final archive; NaN for empty cells."""
    grid = np.full(ARCHIVE_DIMS, np.nan)
    for elite in archive.elites:
        grid[elite.cell] = elite.fitness
    return grid


# ---------------------------------------------------------------- the archive in a checkpoint (data only)

ARCHIVE_STATE_PREFIX = "archive."


class ArchiveStateError(ValueError):
    """A checkpoint's archive arrays or fields that do not make an archive of this code's shape."""


def archive_state(archive: GridArchive) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The archive as JSON-able fields and arrays (``ARCHIVE_STATE_PREFIX`` + field name), for a checkpoint.

    Arrays hold every stored field of every elite in pyribs' storage order (the
    order elites were first placed), so ``restore_archive`` rebuilds the same
    store; the running sum of objectives that pyribs keeps (its QD-score and
    mean come from it, not from a fresh sum) and its own generator's state are
    fields, so a resumed run's metrics are the same bits as an uninterrupted one's.
    pyribs has no public way to save or rebuild an archive but pickling: the
    private parts used here are pinned by tests/evolution/test_pyribs_private.py.
    """
    data = archive.data()  # pyribs' storage order
    arrays = {ARCHIVE_STATE_PREFIX + name: np.ascontiguousarray(values) for name, values in data.items()}
    stats = archive.stats
    fields = {
        "elites": len(archive),
        # pyribs keeps it incrementally, with no public accessor (and types it None, its value before any add).
        "objective_sum": float(archive._objective_sum),  # type: ignore[arg-type]
        "obj_max": None if stats.obj_max is None else float(stats.obj_max),
        "qd_score": float(stats.qd_score),
        "rng_state": archive._rng.bit_generator.state,
    }
    return fields, arrays


def restore_archive(fields: dict[str, Any], arrays: dict[str, np.ndarray]) -> GridArchive:
    """The archive ``archive_state`` described; ArchiveStateError names what does not fit."""
    archive = make_archive()
    expected = archive.dtypes
    count = fields.get("elites")
    if not is_whole(count) or not 0 <= count <= archive.cells:
        raise ArchiveStateError(f"elite count {count!r} is not in [0, {archive.cells}]")
    columns: dict[str, np.ndarray] = {}
    for name, dtype in expected.items():
        values = arrays.get(ARCHIVE_STATE_PREFIX + name)
        if values is None:
            raise ArchiveStateError(f"the array {name!r} is missing")
        if values.dtype != np.dtype(dtype) or len(values) != count:
            raise ArchiveStateError(f"the array {name!r} is {values.dtype}[{len(values)}], "
                                    f"not {np.dtype(dtype)}[{count}]")
        columns[name] = values
    shapes = {"solution": (count, GENOME_LENGTH), "measures": (count, len(ARCHIVE_DIMS))}
    for name, values in columns.items():
        if values.shape != shapes.get(name, (count,)):
            raise ArchiveStateError(f"the array {name!r} has shape {values.shape}")
    index = columns.pop("index")
    if count and (index.min() < 0 or index.max() >= archive.cells or len(np.unique(index)) != count):
        raise ArchiveStateError("the cell indices are out of range or repeated")
    # One at a time, in the saved order: pyribs' storage order (its occupied list) is then the same as before.
    for row in range(count):
        archive._store.add(index[row:row + 1], {name: values[row:row + 1] for name, values in columns.items()})
    try:
        objective_sum = float(fields["objective_sum"])
        if count:
            best = int(index[int(np.argmax(columns["objective"]))])
            # A 0-d array of the archive's dtype, as pyribs' own add passes it (its hint says a scalar).
            archive._stats_update(np.asarray(objective_sum, dtype=expected["objective"]), best)  # type: ignore[arg-type]
        archive._rng.bit_generator.state = fields["rng_state"]
    except (KeyError, TypeError, ValueError) as exc:
        raise ArchiveStateError(f"bad field {exc}") from exc
    stats = archive.stats
    saved = (fields.get("obj_max"), fields.get("qd_score"))
    now = (None if stats.obj_max is None else float(stats.obj_max), float(stats.qd_score))
    if saved != now:
        raise ArchiveStateError(f"best fitness and QD-score {saved} do not match the elites' {now}")
    return archive
