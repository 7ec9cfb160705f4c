"""Lineage: every evaluated design's id, parents and operator, and how much of it came from the human seeds.

Ids: the initial designs get 0 .. N-1 in the order of ``seeds.json``, then
every child gets the next id, in submission order (failed evaluations
included), so ids are deterministic. A child records the ids of the elites it
was bred from and its operator: ``crossover`` (SBX on its pair, no gene
mutated), ``mutation`` (not crossed, at least one gene mutated), ``both``, or
``copy`` (neither happened: a clone of its parent). An initial design records
its origin: ``human`` with participant and version, or ``random``.

Human-ancestry share: every individual carries one number per gene h in
[0, 1], the part of that gene inherited from human seeds. A human seed has
h = 1 for every gene, a random design h = 0. SBX mixes two parents a and b: for
a gene whose value after crossover is x, the child takes
w h_a + (1 - w) h_b with w = |x - b| / (|x - a| + |x - b|) (the closer x is to
a's value, the more of the gene is a's; w = 1/2 where a = b). Mutation moves a
gene but it still descends from the same parent, so it keeps its h; a copy
keeps its parent's. An individual's human-ancestry share is the mean of h over
the genes its design uses (the first ``len(allele_paths(design))``; the tail of
the 53 is ignored by the decoder). ``human_ancestor`` is whether any human seed
is among its ancestors at all (the OR over its parents).

State for resume (``LineageState``, kept as data in the run's checkpoint): the next
id, the id of each cell's elite, h and the human-ancestor flag of the current
elites (the only possible parents), and the length of ``lineage.csv``; the file
is cut back to that length on resume, as ``metrics.csv`` is, so a resumed run's
lineage is the same, byte for byte, as an uninterrupted one.

``lineage.csv``: one row per evaluated design, appended and fsynced once per
iteration: ``LINEAGE_COLUMNS``; ``parents`` is ids joined by ``;``, ``cell``
the archive cell index (-1: failed evaluation), ``entered`` 1 when it became
its cell's elite in that iteration.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from ribs.archives import GridArchive

from evorobogami.evolution.archive import elites_by_index
from evorobogami.evolution.errors import RunDirectoryError
from evorobogami.evolution.evaluation import Evaluation
from evorobogami.evolution.operators import VariationTrace
from evorobogami.evolution.run_folder import LINEAGE_FILE, RunFolder, read_csv_rows, whole_number
from evorobogami.sim.design import allele_paths, design_from_genome

if TYPE_CHECKING:
    from evorobogami.evolution.seeding import SeedOrigin

LINEAGE_COLUMNS = ("id", "iteration", "parents", "operator", "origin", "fitness", "cell", "entered", "human_share",
                   "human_ancestor")
OPERATORS = ("human", "random", "crossover", "mutation", "both", "copy")


@dataclass
class LineageState:
    """What a checkpoint keeps of the lineage (see the module docstring)."""

    next_id: int = 0
    cell_elite: dict[int, int] = field(default_factory=dict)  # archive cell index -> elite id
    shares: dict[int, np.ndarray] = field(default_factory=dict)  # elite id -> h per gene
    human_ancestor: dict[int, bool] = field(default_factory=dict)  # elite id -> any human seed among its ancestors
    file_offset: int = 0

    def to_data(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able fields and arrays for a checkpoint (the tables as pairs, in their order)."""
        ids = list(self.shares)
        shares = np.array([self.shares[i] for i in ids], dtype=float) if ids else np.zeros((0, 0))
        fields = {"next_id": self.next_id, "cell_elite": [[cell, elite] for cell, elite in self.cell_elite.items()],
                  "share_ids": ids, "human_ancestor": [[elite, flag] for elite, flag in self.human_ancestor.items()],
                  "file_offset": self.file_offset}
        return fields, {LINEAGE_SHARES_ARRAY: shares}

    @staticmethod
    def from_data(fields: dict[str, Any], arrays: dict[str, np.ndarray]) -> LineageState:
        """The state ``to_data`` described; ValueError names what does not fit."""
        try:
            ids = [whole_number(i, "elite id") for i in fields["share_ids"]]
            shares = arrays[LINEAGE_SHARES_ARRAY]
            if shares.dtype != np.float64 or shares.ndim != 2 or len(shares) != len(ids):
                raise ValueError(f"the shares array is {shares.dtype}{list(shares.shape)} for {len(ids)} elites")
            return LineageState(
                next_id=whole_number(fields["next_id"], "next id"),
                cell_elite={whole_number(cell, "cell"): whole_number(elite, "elite id")
                            for cell, elite in fields["cell_elite"]},
                shares={elite: shares[row].copy() for row, elite in enumerate(ids)},
                human_ancestor={whole_number(elite, "elite id"): _flag(flag)
                                for elite, flag in fields["human_ancestor"]},
                file_offset=whole_number(fields["file_offset"], "file offset"),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"bad lineage field {exc}") from exc


LINEAGE_SHARES_ARRAY = "lineage.shares"


def _flag(value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{value!r} is not true or false")
    return value


@dataclass(frozen=True)
class Batch:
    """One batch's designs as the lineage sees them, before evaluation."""

    ids: np.ndarray  # (n,)
    parents: list[tuple[int, ...]]
    operators: list[str]
    origins: list[str]
    shares: np.ndarray  # (n, G)
    human_ancestor: np.ndarray  # (n,) bool
    before: dict[int, float]  # cell index -> its elite's fitness before this batch


def human_share(genome: np.ndarray, share: np.ndarray) -> float:
    """The mean of ``share`` over the genes the genome's design uses."""
    used = len(allele_paths(design_from_genome(genome)))
    return float(np.mean(share[:used]))


def sbx_weights(child: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Per gene, how much of the child's value is the first parent's: |x - b| / (|x - a| + |x - b|), 1/2 if a = b."""
    to_first, to_second = np.abs(child - first), np.abs(child - second)
    total = to_first + to_second
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, to_second / np.where(total > 0, total, 1.0), 0.5)


class Lineage:
    """Keeps a run's lineage; the run calls ``initial`` or ``children``, then ``settle`` after inserting."""

    def __init__(self, folder: Path, state: LineageState | None = None) -> None:
        self.folder = RunFolder(folder)
        self.path = self.folder.file(LINEAGE_FILE)
        self.state = state if state is not None else LineageState()

    # ------------------------------------------------------------ the file

    def cut_file(self) -> None:
        """Drop the rows after the checkpoint's point (the iteration being redone)."""
        self.folder.cut_file(LINEAGE_FILE, self.state.file_offset)

    # ------------------------------------------------------------ batches

    def _ids(self, count: int) -> np.ndarray:
        ids = np.arange(self.state.next_id, self.state.next_id + count, dtype=np.int64)
        self.state.next_id += count
        return ids

    def initial(self, genomes: np.ndarray, origins: list[SeedOrigin]) -> Batch:
        """The initial population: human seeds (h = 1) and random designs (h = 0), in ``seeds.json`` order."""
        human = np.array([o.human for o in origins], dtype=bool)
        shares = np.repeat(human[:, None].astype(float), genomes.shape[1], axis=1)
        labels = [f"{o.participant}:{o.version}" if h else "random" for o, h in zip(origins, human,
                                                                                                  strict=True)]
        return Batch(ids=self._ids(len(genomes)), parents=[() for _ in origins],
                     operators=["human" if h else "random" for h in human], origins=labels, shares=shares,
                     human_ancestor=human.copy(), before={})

    def children(self, archive: GridArchive, trace: VariationTrace, children: np.ndarray) -> Batch:
        """A batch from ``make_children(..., trace=trace)`` on ``elites_by_index(archive)["solution"]``."""
        assert trace.parent_rows is not None and trace.crossed is not None and trace.after_crossover is not None
        current = elites_by_index(archive)
        cells, elites = current["index"], current["solution"]
        count = len(children)
        rows = trace.parent_rows
        parent_ids = [self.state.cell_elite[int(cells[row])] for row in rows]
        parents: list[tuple[int, ...]] = []
        operators: list[str] = []
        shares = np.empty_like(children, dtype=float)
        ancestor = np.zeros(count, dtype=bool)
        for k in range(count):
            pair = k // 2
            mine, other = (2 * pair, 2 * pair + 1) if k % 2 == 0 else (2 * pair + 1, 2 * pair)
            mutated = bool(np.any(children[k] != trace.after_crossover[k]))
            own = parent_ids[mine]
            if trace.crossed[pair]:
                mate = parent_ids[other]
                weight = sbx_weights(trace.after_crossover[k], elites[rows[mine]], elites[rows[other]])
                shares[k] = weight * self.state.shares[own] + (1.0 - weight) * self.state.shares[mate]
                ancestor[k] = self.state.human_ancestor[own] or self.state.human_ancestor[mate]
                parents.append((own, mate))
                operators.append("both" if mutated else "crossover")
            else:
                shares[k] = self.state.shares[own]
                ancestor[k] = self.state.human_ancestor[own]
                parents.append((own,))
                operators.append("mutation" if mutated else "copy")
        before = {int(cell): float(value) for cell, value in zip(cells, current["objective"], strict=True)}
        return Batch(ids=self._ids(count), parents=parents, operators=operators, origins=[""] * count,
                     shares=shares, human_ancestor=ancestor, before=before)

    def settle(
        self, batch: Batch, archive: GridArchive, genomes: np.ndarray, evaluations: list[Evaluation], iteration: int
    ) -> None:
        """After ``insert``: note which designs became elites, drop the replaced ones, append the rows.

        A design entered its cell when the cell was empty or held a worse elite before this batch and its elite
        now is this design (the first of the batch with that fitness and genome, pyribs' rule on ties).
        """
        ok = [not e.failed and math.isfinite(e.fitness) for e in evaluations]
        cells = np.full(len(genomes), -1, dtype=np.int64)
        if any(ok):
            features = np.array([e.features for e, good in zip(evaluations, ok, strict=True) if good])
            cells[np.array(ok)] = archive.index_of(features)
        elites = elites_by_index(archive)
        now = {int(index): row for row, index in enumerate(elites["index"])}
        entered = np.zeros(len(genomes), dtype=bool)
        taken: set[int] = set()
        for k in range(len(genomes)):
            cell = int(cells[k])
            if cell < 0 or cell in taken or cell not in now:
                continue
            row = now[cell]
            objective = float(elites["objective"][row])
            improved = cell not in batch.before or objective > batch.before[cell]
            if improved and objective == evaluations[k].fitness and np.array_equal(elites["solution"][row],
                                                                                    genomes[k]):
                entered[k] = True
                taken.add(cell)
        state = self.state
        for j in np.flatnonzero(entered):
            cell, new_id = int(cells[j]), int(batch.ids[j])
            state.cell_elite[cell] = new_id
            state.shares[new_id] = batch.shares[j]
            state.human_ancestor[new_id] = bool(batch.human_ancestor[j])
        alive = set(state.cell_elite.values())
        for table in (state.shares, state.human_ancestor):
            for dead in [i for i in table if i not in alive]:
                del table[dead]
        self._append(batch, genomes, evaluations, cells, entered, iteration)

    def _append(self, batch: Batch, genomes: np.ndarray, evaluations: list[Evaluation], cells: np.ndarray,
                entered: np.ndarray, iteration: int) -> None:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        for k in range(len(genomes)):
            fitness = evaluations[k].fitness
            writer.writerow([
                int(batch.ids[k]), iteration, ";".join(str(p) for p in batch.parents[k]), batch.operators[k],
                batch.origins[k], repr(float(fitness)) if math.isfinite(fitness) else "", int(cells[k]),
                int(entered[k]), repr(human_share(genomes[k], batch.shares[k])), int(batch.human_ancestor[k]),
            ])
        data = buffer.getvalue().encode()
        # The file starts with the initial population's rows (a run killed before them leaves none).
        fresh = self.state.file_offset == 0
        if fresh:
            data = (",".join(LINEAGE_COLUMNS) + "\n").encode() + data
        self.folder.append_bytes(LINEAGE_FILE, data, create=fresh)
        self.state.file_offset += len(data)


@dataclass(frozen=True)
class LineageRecord:
    """One row of ``lineage.csv``; fitness NaN for a failed evaluation, cell -1 then."""

    id: int
    iteration: int
    parents: tuple[int, ...]
    operator: str
    origin: str
    fitness: float
    cell: int
    entered: bool
    human_share: float
    human_ancestor: bool


def read_lineage_rows(run_dir: Path, *, up_to: int | None = None) -> list[LineageRecord]:
    """``lineage.csv`` (its first ``up_to`` bytes) as typed rows; any row that does not parse names its line."""
    folder = RunFolder(run_dir)
    path = folder.file(LINEAGE_FILE)
    text = folder.read_appended_text(LINEAGE_FILE, what="lineage file", up_to=up_to)
    if not text:
        return []
    typed = []
    for line, row in read_csv_rows(text, path=path, columns=LINEAGE_COLUMNS):
        cells = dict(zip(LINEAGE_COLUMNS, row, strict=True))
        try:
            typed.append(LineageRecord(
                id=int(cells["id"]), iteration=int(cells["iteration"]),
                parents=tuple(int(p) for p in cells["parents"].split(";") if p),
                operator=_choice(cells["operator"], OPERATORS), origin=cells["origin"],
                fitness=float(cells["fitness"]) if cells["fitness"] else math.nan, cell=int(cells["cell"]),
                entered=_bit(cells["entered"]), human_share=float(cells["human_share"]),
                human_ancestor=_bit(cells["human_ancestor"]),
            ))
        except ValueError as exc:
            raise RunDirectoryError(f"{path} line {line}: {exc}") from None
    return typed


def _choice(value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{value[:40]!r} is not one of {', '.join(allowed)}")
    return value


def _bit(value: str) -> bool:
    if value not in ("0", "1"):
        raise ValueError(f"{value[:40]!r} is not 0 or 1")
    return value == "1"
