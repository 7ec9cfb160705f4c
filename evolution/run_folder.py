"""The run folder: its file names and formats, and the only code that reads or writes them.

A run lives in one folder:

- ``run.json``: the run's configuration (written first, rewritten on resume
  when ``iterations`` grows).
- ``seeds.json``: the initial population, human designs first (participant,
  version, recorded fitness) then random genomes.
- ``metrics.csv``: one row per iteration (0 = the initial population), appended
  and fsynced as it happens: ``METRIC_COLUMNS``.
- ``checkpoint.pkl``: after every iteration, written atomically (a temporary
  file, fsync, ``os.replace``, fsync of the folder): a header line with the
  payload's length and sha256, then the pickled payload: the pyribs archive
  object itself, the numpy generator's state (the run's only random state,
  see ``evolution.operators``), the iteration, the counters and the length of
  ``metrics.csv`` at that point. The checkpoint it replaces is kept as
  ``checkpoint.previous.pkl``, so a damaged last checkpoint (the checksum does
  not match) falls back one iteration; the iteration is redone with the same
  random draws, so the run still ends bit for bit as an uninterrupted one.
- ``archive.json``: when the run reaches its last iteration, every elite's
  cell, fitness, features, genome and design JSON (``evolution.archive``).
- ``lineage.csv``: every evaluated design's id, parents, operator and
  human-ancestry share, one fsynced block of rows per iteration, written and
  cut back (to the checkpoint's ``lineage.file_offset``) by
  ``evolution.lineage``; its state is in the checkpoint.

Every file is read as a user's file (``evorobogami.files``): a damaged or
hand-edited one is a ``RunDirectoryError`` naming it, never a traceback.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evorobogami.evolution.errors import RunDirectoryError
from evorobogami.files import MIB, atomic_write_bytes, nan_to_none, read_user_bytes, read_user_json, read_user_text

if TYPE_CHECKING:  # pyribs (and numba under it) takes seconds to import: not needed to refuse a bad folder
    from ribs.archives import GridArchive

    from evorobogami.evolution.lineage import LineageState

RUN_FILE = "run.json"
SEEDS_FILE = "seeds.json"
METRICS_FILE = "metrics.csv"
CHECKPOINT_FILE = "checkpoint.pkl"
PREVIOUS_CHECKPOINT_FILE = "checkpoint.previous.pkl"
ARCHIVE_FILE = "archive.json"
LINEAGE_FILE = "lineage.csv"
RUN_FILES = (RUN_FILE, SEEDS_FILE, METRICS_FILE, CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE, ARCHIVE_FILE, LINEAGE_FILE)

RUN_FORMAT = "evorobogami-run"
CHECKPOINT_FORMAT = "evorobogami-checkpoint"
FORMAT_VERSION = 1
# Version 1 was the bare pickle; version 2 puts "evorobogami-checkpoint 2 LENGTH SHA256\n" before it.
CHECKPOINT_VERSION = 2
_CHECKPOINT_MAGIC = CHECKPOINT_FORMAT.encode() + b" "

# Limits for reading the folder's own files back: far above what a run writes
# (2000 iterations of metrics are ~0.4 MB, a full 20x20 archive ~1.5 MB).
MAX_SMALL_FILE_BYTES = MIB
MAX_LARGE_FILE_BYTES = 512 * MIB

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


@dataclass
class RunState:
    """Everything a run needs to go on from the end of an iteration (what a checkpoint holds)."""

    archive: GridArchive
    rng: np.random.Generator
    iteration: int
    evaluations: int
    failed_evaluations: int
    metrics_offset: int
    wall_seconds: float
    lineage: LineageState | None = None  # None: a checkpoint from before lineage was recorded


@dataclass(frozen=True)
class Checkpoint:
    state: RunState
    note: str | None  # set when the last checkpoint was unusable and the previous one was taken


class RunFolder:
    """One run's folder. Nothing is created or changed until a write method is called."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __str__(self) -> str:
        return str(self.path)

    def file(self, name: str) -> Path:
        return self.path / name

    # ------------------------------------------------------------ what is there

    def has_run(self) -> bool:
        return self.file(RUN_FILE).exists()

    def existing_files(self) -> list[str]:
        return [name for name in RUN_FILES if self.file(name).exists()]

    def has_checkpoint(self) -> bool:
        return self.file(CHECKPOINT_FILE).exists() or self.file(PREVIOUS_CHECKPOINT_FILE).exists()

    def has_results(self) -> bool:
        """Whether anything computed is saved: a checkpoint, a final archive or a metrics row."""
        if self.has_checkpoint() or self.file(ARCHIVE_FILE).exists():
            return True
        metrics = self.file(METRICS_FILE)
        return metrics.exists() and metrics.stat().st_size > len(_metrics_header())

    def check_can_hold_a_run(self) -> None:
        """Refuse a path that is a file, or lies under one, before anything is computed or made."""
        if self.path.exists() and not self.path.is_dir():
            raise RunDirectoryError(f"run folder {self.path} is a file, not a folder")
        for parent in self.path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise RunDirectoryError(f"cannot make run folder {self.path}: {parent} is a file, not a folder")
                break

    def is_complete(self, iterations: int | None = None) -> bool:
        """Whether the folder holds a finished run (of at least ``iterations`` iterations)."""
        if not self.file(ARCHIVE_FILE).exists():
            return False
        try:
            document = self.read_archive()
            return iterations is None or int(document.get("iteration", -1)) >= iterations
        except (RunDirectoryError, TypeError, ValueError):
            return False

    # ------------------------------------------------------------ writing

    def create(self) -> None:
        self.check_can_hold_a_run()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirectoryError(f"cannot make run folder {self.path}: {exc.strerror or exc}") from exc

    def remove_run(self) -> None:
        """Delete the run's files (only those this module names), for an explicit restart."""
        for name in RUN_FILES:
            self.file(name).unlink(missing_ok=True)

    def write_run(self, config: dict[str, Any]) -> None:
        self._write_json(RUN_FILE, {"format": RUN_FORMAT, "format_version": FORMAT_VERSION, "config": config})

    def write_seeds(self, document: dict[str, Any]) -> None:
        self._write_json(SEEDS_FILE, document)

    def write_archive(self, document: dict[str, Any]) -> None:
        self._write_json(ARCHIVE_FILE, document)

    def start_metrics(self) -> int:
        """A metrics file holding only its header; returns its length in bytes."""
        header = _metrics_header()
        atomic_write_bytes(self.file(METRICS_FILE), header)
        return len(header)

    def append_metrics(self, values: dict[str, Any]) -> int:
        """Append one row (fsynced before returning); returns its length in bytes."""
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow([_format_cell(values[column]) for column in METRIC_COLUMNS])
        row = buffer.getvalue().encode()
        with open(self.file(METRICS_FILE), "ab") as handle:
            handle.write(row)
            handle.flush()
            os.fsync(handle.fileno())
        return len(row)

    def cut_metrics(self, offset: int) -> None:
        """Drop the rows after a checkpoint's point (the iterations it is about to redo)."""
        metrics = self.file(METRICS_FILE)
        if not metrics.is_file() or metrics.stat().st_size < offset:
            raise RunDirectoryError(f"{metrics} is shorter than its checkpoint says; the run folder was changed")
        os.truncate(metrics, offset)

    def save_checkpoint(self, config: dict[str, Any], state: RunState) -> None:
        payload = pickle.dumps(
            {
                "format": CHECKPOINT_FORMAT,
                "format_version": CHECKPOINT_VERSION,
                "config": config,
                "iteration": state.iteration,
                "evaluations": state.evaluations,
                "failed_evaluations": state.failed_evaluations,
                "metrics_offset": state.metrics_offset,
                "wall_seconds": state.wall_seconds,
                "rng_state": state.rng.bit_generator.state,
                "archive": state.archive,
                "lineage": state.lineage,
            },
            protocol=pickle.HIGHEST_PROTOCOL,
        )
        digest = hashlib.sha256(payload).hexdigest()
        header = _CHECKPOINT_MAGIC + f"{CHECKPOINT_VERSION} {len(payload)} {digest}\n".encode()
        current = self.file(CHECKPOINT_FILE)
        if current.exists():
            # A crash between this rename and the write below leaves only the previous checkpoint: still a
            # consistent point (metrics.csv is cut back to it on resume).
            os.replace(current, self.file(PREVIOUS_CHECKPOINT_FILE))
        atomic_write_bytes(current, header + payload)

    # ------------------------------------------------------------ reading

    def read_run(self) -> dict[str, Any]:
        """The configuration stored in ``run.json`` (as written by ``write_run``)."""
        path = self.file(RUN_FILE)
        document = read_user_json(path, what="run file", max_bytes=MAX_SMALL_FILE_BYTES, error=RunDirectoryError)
        if not isinstance(document, dict) or document.get("format") != RUN_FORMAT:
            raise RunDirectoryError(f"{path}: not an evolution run file")
        if document.get("format_version") != FORMAT_VERSION:
            raise RunDirectoryError(f"{path}: run file version {document.get('format_version')!r} is not supported "
                                    f"(this version reads {FORMAT_VERSION})")
        config = document.get("config")
        if not isinstance(config, dict):
            raise RunDirectoryError(f"{path}: the run file has no configuration")
        return config

    def read_archive(self) -> dict[str, Any]:
        path = self.file(ARCHIVE_FILE)
        document = read_user_json(path, what="final archive", max_bytes=MAX_LARGE_FILE_BYTES, error=RunDirectoryError)
        if not isinstance(document, dict):
            raise RunDirectoryError(f"{path}: not a final archive")
        return document

    def read_seeds(self) -> dict[str, Any]:
        """``seeds.json``: the initial population, human designs first, each with its origin."""
        path = self.file(SEEDS_FILE)
        document = read_user_json(path, what="seeds file", max_bytes=MAX_LARGE_FILE_BYTES, error=RunDirectoryError)
        if not isinstance(document, dict) or not isinstance(document.get("population"), list):
            raise RunDirectoryError(f"{path}: not a seeds file (no 'population' list)")
        return document

    def read_metrics(self) -> dict[str, np.ndarray]:
        """``metrics.csv`` as one float array per column."""
        path = self.file(METRICS_FILE)
        text = read_user_text(path, what="metrics file", max_bytes=MAX_LARGE_FILE_BYTES, error=RunDirectoryError)
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
        try:
            return {column: np.array([float(row[column]) for row in rows]) for column in METRIC_COLUMNS}
        except (KeyError, TypeError, ValueError) as exc:
            raise RunDirectoryError(f"{path}: malformed metrics ({exc})") from exc

    def load_checkpoint(self) -> Checkpoint:
        """The last checkpoint, or the previous one when the last is missing or damaged (the note says which)."""
        current, previous = self.file(CHECKPOINT_FILE), self.file(PREVIOUS_CHECKPOINT_FILE)
        try:
            return Checkpoint(_read_checkpoint(current), note=None)
        except RunDirectoryError as exc:
            problem = str(exc)
            if not previous.exists():
                raise
        try:
            state = _read_checkpoint(previous)
        except RunDirectoryError as exc:
            raise RunDirectoryError(f"{problem}; the previous one is unusable too ({exc})") from exc
        note = (f"{problem}; resuming from {previous.name}, one iteration back (iteration {state.iteration}), "
                "which is redone with the same random draws")
        return Checkpoint(state, note=note)

    def _write_json(self, name: str, document: dict[str, Any]) -> None:
        text = json.dumps(nan_to_none(document), indent=1, allow_nan=False) + "\n"
        atomic_write_bytes(self.file(name), text.encode("utf-8"))


def _metrics_header() -> bytes:
    return (",".join(METRIC_COLUMNS) + "\n").encode()


def _format_cell(value: Any) -> str:
    # repr() of a float is the shortest string that reads back to the same bits.
    return repr(float(value)) if isinstance(value, float) else str(value)


def _read_checkpoint(path: Path) -> RunState:
    if not path.exists():
        raise RunDirectoryError(f"{path} is missing")
    data = read_user_bytes(path, what="checkpoint", max_bytes=MAX_LARGE_FILE_BYTES, error=RunDirectoryError)
    payload = _verified_payload(path, data)
    try:
        document = pickle.loads(payload)
    except Exception as exc:  # a version-1 checkpoint has no checksum: unpickling damaged bytes fails in many ways
        raise RunDirectoryError(f"{path}: damaged checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(document, dict) or document.get("format") != CHECKPOINT_FORMAT:
        raise RunDirectoryError(f"{path}: not an evolution checkpoint")
    try:
        rng = np.random.default_rng()
        rng.bit_generator.state = document["rng_state"]
        return RunState(
            archive=document["archive"],
            rng=rng,
            iteration=int(document["iteration"]),
            evaluations=int(document["evaluations"]),
            failed_evaluations=int(document["failed_evaluations"]),
            metrics_offset=int(document["metrics_offset"]),
            wall_seconds=float(document["wall_seconds"]),
            lineage=document.get("lineage"),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise RunDirectoryError(f"{path}: damaged checkpoint (bad field {exc})") from exc


def _verified_payload(path: Path, data: bytes) -> bytes:
    """The pickled payload after checking the header's length and sha256 (version 1: the bare pickle)."""
    if not data.startswith(_CHECKPOINT_MAGIC):
        return data  # version 1, written before checkpoints carried a checksum
    header, _, payload = data.partition(b"\n")
    try:
        _, version, length, digest = header.decode("ascii").split(" ")
        version_number, expected_length = int(version), int(length)
    except (UnicodeDecodeError, ValueError) as exc:
        raise RunDirectoryError(f"{path}: damaged checkpoint (unreadable header)") from exc
    if version_number != CHECKPOINT_VERSION:
        raise RunDirectoryError(f"{path}: checkpoint version {version_number} is not supported "
                                f"(this version reads {CHECKPOINT_VERSION})")
    if len(payload) != expected_length:
        raise RunDirectoryError(f"{path}: damaged checkpoint ({len(payload)} bytes, its header says {expected_length})")
    if hashlib.sha256(payload).hexdigest() != digest:
        raise RunDirectoryError(f"{path}: damaged checkpoint (its sha256 does not match)")
    return payload
