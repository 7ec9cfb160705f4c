"""The run folder: its file names and formats, and the only code that reads or writes them.

A run lives in one folder:

- ``run.json``: the run's configuration (written first, rewritten on resume
  when ``iterations`` grows).
- ``seeds.json``: the initial population, human designs first (participant,
  version, recorded fitness) then random genomes.
- ``metrics.csv``: one row per iteration (0 = the initial population), appended
  and fsynced as it happens: ``METRIC_COLUMNS``.
- ``checkpoint.ckpt``: after every iteration, written atomically (a temporary
  file, fsync, ``os.replace``, fsync of the folder): a header line
  ``evorobogami-checkpoint 3 LENGTH SHA256`` then LENGTH bytes of ``.npz``
  (numpy's uncompressed zip of arrays, read with ``allow_pickle=False``): the
  archive's stored fields per elite (``evolution.archive.archive_state``), the
  lineage's per-gene human shares, and ``document``, the UTF-8 JSON of
  everything else: the run's settings, the iteration, the counters, the length
  of ``metrics.csv`` and ``lineage.csv`` at that point, the numpy generator's
  state (the run's only random state, see ``evolution.operators``) and the
  archive's own. It holds data only: reading one never runs code. The
  checkpoint it replaces is kept as ``checkpoint.previous.ckpt``, so a damaged
  last checkpoint (the checksum does not match) falls back one iteration, with
  a note saying so; the iteration is redone with the same random draws, so the
  run still ends bit for bit as an uninterrupted one.
- ``archive.json``: when the run reaches its last iteration, every elite's
  cell, fitness, features, genome and design JSON (``evolution.archive``).
- ``lineage.csv``: every evaluated design's id, parents, operator and
  human-ancestry share, one fsynced block of rows per iteration, written and
  cut back (to the checkpoint's ``lineage.file_offset``) by
  ``evolution.lineage``; its state is in the checkpoint.

- ``run.lock``: the writer's lock. The one process writing the folder
  (``evolve``, ``evolve --resume``, ``experiment`` reaching this run) holds an
  ``flock`` on it, with its pid, host and start time written inside (emptied
  when it ends); a second writer is refused at once with one line naming the
  holder, exit 2, so two writers never interleave their rows. A campaign's
  runs folder has ``campaign.lock``, the same for ``experiment``. Not a run
  file: it is never read as data, and a FIFO, a device or a folder in its
  place is refused, never used as a lock.

Checkpoint versions 1 (a bare pickle) and 2 (the header, then a pickle) were
``checkpoint.pkl`` and ``checkpoint.previous.pkl``. Unpickling runs whatever
code the file names, and run folders are handed from one researcher to
another, so they are read only when the caller says it trusts the folder
(``evolve --resume --trust-pickle``); the next checkpoint is written as
version 3.

On resume the checkpoint's settings must be ``run.json``'s, and every row of
``metrics.csv`` and ``lineage.csv`` it covers must parse; otherwise the
folder was changed and is refused. Every file is read as a user's file
(``evorobogami.files``) and no symbolic link inside the folder is followed: a
damaged, hand-edited or linked one is a ``RunDirectoryError`` naming it,
never a traceback.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import json
import os
import pickle
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ParamSpec, TypeVar

import numpy as np

from evorobogami.evolution.errors import RunConfigError, RunDirectoryError
from evorobogami.fields import is_number, is_whole
from evorobogami.files import (
    MIB,
    atomic_write_bytes,
    decode_user_text,
    folder_lock,
    nan_to_none,
    open_in_folder,
    parse_user_json,
    read_user_bytes,
    read_user_json,
    refuse_links,
)

if TYPE_CHECKING:  # pyribs (and numba under it) takes seconds to import: not needed to refuse a bad folder
    from ribs.archives import GridArchive

    from evorobogami.evolution.archive import FinalArchive
    from evorobogami.evolution.lineage import LineageState
    from evorobogami.evolution.run import RunConfig
    from evorobogami.evolution.seeding import RunSeeds

RUN_FILE = "run.json"
SEEDS_FILE = "seeds.json"
METRICS_FILE = "metrics.csv"
CHECKPOINT_FILE = "checkpoint.ckpt"
PREVIOUS_CHECKPOINT_FILE = "checkpoint.previous.ckpt"
PICKLE_CHECKPOINT_FILE = "checkpoint.pkl"  # versions 1 and 2
PREVIOUS_PICKLE_CHECKPOINT_FILE = "checkpoint.previous.pkl"
ARCHIVE_FILE = "archive.json"
LINEAGE_FILE = "lineage.csv"
CHECKPOINT_FILES = (CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE, PICKLE_CHECKPOINT_FILE, PREVIOUS_PICKLE_CHECKPOINT_FILE)
RUN_FILES = (RUN_FILE, SEEDS_FILE, METRICS_FILE, *CHECKPOINT_FILES, ARCHIVE_FILE, LINEAGE_FILE)

CAMPAIGN_FILE = "campaign.json"  # in a campaign's runs folder: its settings, for the analysis
# The writer's lock: an flock held by the one process writing the folder (``evolve``, ``experiment``), emptied
# of its holder record when it ends. Not a run file: a run is never judged by it, nor removed with one.
RUN_LOCK = "run.lock"
CAMPAIGN_LOCK = "campaign.lock"

# A run's limits (``evolution.run.RunConfig`` checks them), here so that the CLI refuses a value out of range
# before it imports pyribs and the simulator. Iterations and batch: far above the paper's 2000 x 30 (and any
# cluster's batch), low enough that a typo is refused at once instead of allocating a billion genomes.
MAX_DURATION_S = 600.0
MAX_ITERATIONS = 1_000_000
MAX_BATCH = 100_000

RUN_FORMAT = "evorobogami-run"
ARCHIVE_FORMAT = "evorobogami-archive"  # archive.json (``evolution.archive.archive_to_json``)
ARCHIVE_FORMAT_VERSION = 1
CHECKPOINT_FORMAT = "evorobogami-checkpoint"
FORMAT_VERSION = 1
# Version 1 was the bare pickle, version 2 the header then a pickle, version 3 the header then an .npz.
CHECKPOINT_VERSION = 3
PICKLE_CHECKPOINT_VERSIONS = (1, 2)
CHECKPOINT_MAGIC = CHECKPOINT_FORMAT.encode() + b" "
_DOCUMENT_ARRAY = "document"
# A last checkpoint -> the one its save keeps: a missing last one beside its previous one is worth a note.
_NEWER_OF = {CHECKPOINT_FILE: PREVIOUS_CHECKPOINT_FILE, PICKLE_CHECKPOINT_FILE: PREVIOUS_PICKLE_CHECKPOINT_FILE}
_PICKLE_MAGIC = b"\x80"  # every pickle of protocol 2 or later starts with PROTO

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


@dataclass(kw_only=True)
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
    config: RunConfig  # the settings the checkpoint was made with
    note: str | None  # set when the last checkpoint was unusable and an older one was taken


class PickleCheckpointError(RunDirectoryError):
    """A version 1 or 2 checkpoint (a pickle) met without ``trust_pickle``: never fallen back from, never read."""


@contextmanager
def writing(path: Path) -> Iterator[None]:
    """An ``OSError`` while writing ``path`` (a full disk, a read-only folder) as one line naming it."""
    try:
        yield
    except OSError as exc:
        raise RunDirectoryError(f"cannot write {exc.filename or path}: {exc.strerror or exc}") from exc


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
        return any(os.path.lexists(self.file(name)) for name in CHECKPOINT_FILES)

    def has_results(self) -> bool:
        """Whether anything computed is saved: a checkpoint, a final archive or a metrics row."""
        if self.has_checkpoint() or self.file(ARCHIVE_FILE).exists():
            return True
        metrics = self.file(METRICS_FILE)
        return metrics.exists() and metrics.stat().st_size > len(_metrics_header())

    def refuse_links(self) -> None:
        """Refuse the folder when any of its run files is a link, before anything is read, computed or written."""
        for name in RUN_FILES:
            refuse_links(self.file(name), root=self.path, what="a run file", error=RunDirectoryError)

    def check_can_hold_a_run(self) -> None:
        """Refuse a path that is a file, or lies under one, or holds a link among its files, before anything else."""
        if self.path.exists() and not self.path.is_dir():
            raise RunDirectoryError(f"run folder {self.path} is a file, not a folder")
        for parent in self.path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise RunDirectoryError(f"cannot make run folder {self.path}: {parent} is a file, not a folder")
                break
        if self.path.is_dir():
            self.refuse_links()

    def is_complete(self, iterations: int | None = None) -> bool:
        """Whether the folder holds a finished run (of at least ``iterations`` iterations)."""
        if not self.file(ARCHIVE_FILE).exists():
            return False
        try:
            iteration = self.read_archive().iteration
        except RunDirectoryError:
            return False
        return iterations is None or (iteration is not None and iteration >= iterations)

    # ------------------------------------------------------------ writing

    def create(self) -> None:
        self.check_can_hold_a_run()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirectoryError(f"cannot make run folder {self.path}: {exc.strerror or exc}") from exc

    @contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the folder's writer lock (``run.lock``) for the ``with`` block; the folder must exist.

        A second writer (another ``evolve --resume`` on the same folder, an ``experiment`` reaching it) gets a
        ``RunDirectoryError`` at once, naming the holder: two writers would interleave their metrics rows.
        Nested in the same process (the CLI takes it before it starts workers), it is held once.
        """
        with folder_lock(self.path, RUN_LOCK, what="run folder", error=RunDirectoryError):
            yield

    def remove_run(self) -> None:
        """Delete the run's files (only those this module names), for an explicit restart.

        A link among them is removed itself (``unlink`` never follows one): what it pointed at is untouched.
        """
        for name in RUN_FILES:
            with writing(self.file(name)):
                self.file(name).unlink(missing_ok=True)

    def open_file(self, name: str, flags: int) -> int:
        """A descriptor on one of the folder's files, no link followed (``RunDirectoryError`` names one)."""
        path = self.file(name)
        with writing(path):
            return open_in_folder(path, flags, root=self.path, what="a run file", error=RunDirectoryError)

    def append_bytes(self, name: str, data: bytes, *, create: bool = False) -> None:
        """Append ``data`` to a file of the folder and fsync it (``create``: start the file, replacing it)."""
        flags = os.O_WRONLY | (os.O_CREAT | os.O_TRUNC if create else os.O_APPEND)
        fd = self.open_file(name, flags)
        try:
            with writing(self.file(name)):
                view = memoryview(data)
                while view:
                    view = view[os.write(fd, view):]
                os.fsync(fd)
        finally:
            os.close(fd)

    def cut_file(self, name: str, offset: int) -> None:
        """Cut a file of the folder back to ``offset`` bytes (the point of its checkpoint)."""
        path = self.file(name)
        fd = self.open_file(name, os.O_WRONLY)
        try:
            if os.fstat(fd).st_size < offset:
                raise RunDirectoryError(f"{path} is shorter than its checkpoint says; the run folder was changed")
            with writing(path):
                os.ftruncate(fd, offset)
                os.fsync(fd)
        finally:
            os.close(fd)

    def read_bytes(self, name: str, *, what: str, max_bytes: int = MAX_LARGE_FILE_BYTES) -> bytes:
        return read_user_bytes(self.file(name), what=what, max_bytes=max_bytes, error=RunDirectoryError,
                               root=self.path)

    def read_appended_text(self, name: str, *, what: str, up_to: int | None = None) -> str:
        """An appended file (metrics, lineage) as text, cut at the ``up_to`` bytes a checkpoint covers; a file
        shorter than that was changed behind the run's back."""
        data = self.read_bytes(name, what=what)
        if up_to is not None:
            if len(data) < up_to:
                raise RunDirectoryError(f"{self.file(name)} is shorter than its checkpoint says; the run folder was "
                                        "changed")
            data = data[:up_to]
        return decode_user_text(data, where=f"{what} {self.file(name)}", error=RunDirectoryError)

    def write_run(self, config: RunConfig) -> None:
        self._write_json(RUN_FILE, {"format": RUN_FORMAT, "format_version": FORMAT_VERSION,
                                    "config": config.to_dict()})

    def write_seeds(self, seeds: RunSeeds) -> None:
        self._write_json(SEEDS_FILE, seeds.to_json())

    def write_archive(self, document: dict[str, Any]) -> None:
        self._write_json(ARCHIVE_FILE, document)

    def start_metrics(self) -> int:
        """A metrics file holding only its header; returns its length in bytes."""
        header = _metrics_header()
        self._write_bytes(METRICS_FILE, header)
        return len(header)

    def append_metrics(self, values: dict[str, Any]) -> int:
        """Append one row (fsynced before returning); returns its length in bytes."""
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow([_format_cell(values[column]) for column in METRIC_COLUMNS])
        row = buffer.getvalue().encode()
        self.append_bytes(METRICS_FILE, row)
        return len(row)

    def cut_metrics(self, offset: int) -> None:
        """Drop the rows after a checkpoint's point (the iterations it is about to redo)."""
        self.cut_file(METRICS_FILE, offset)

    def save_checkpoint(self, config: RunConfig, state: RunState) -> None:
        from evorobogami.evolution.archive import archive_state

        archive_fields, arrays = archive_state(state.archive)
        lineage_fields = None
        if state.lineage is not None:
            lineage_fields, lineage_arrays = state.lineage.to_data()
            arrays.update(lineage_arrays)
        document = {
            "format": CHECKPOINT_FORMAT,
            "format_version": CHECKPOINT_VERSION,
            "config": config.to_dict(),
            "iteration": state.iteration,
            "evaluations": state.evaluations,
            "failed_evaluations": state.failed_evaluations,
            "metrics_offset": state.metrics_offset,
            "wall_seconds": state.wall_seconds,
            "rng_state": state.rng.bit_generator.state,
            "archive": archive_fields,
            "lineage": lineage_fields,
        }
        text = json.dumps(document, allow_nan=False).encode("utf-8")
        buffer = io.BytesIO()
        members: dict[str, Any] = {**arrays, _DOCUMENT_ARRAY: np.frombuffer(text, dtype=np.uint8)}
        np.savez(buffer, **members)
        payload = buffer.getvalue()
        digest = hashlib.sha256(payload).hexdigest()
        header = CHECKPOINT_MAGIC + f"{CHECKPOINT_VERSION} {len(payload)} {digest}\n".encode()
        current = self.file(CHECKPOINT_FILE)
        if os.path.lexists(current):
            # A crash between this rename and the write below leaves only the previous checkpoint: still a
            # consistent point (metrics.csv is cut back to it on resume). A link is refused before the rename.
            for name in (CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE):
                refuse_links(self.file(name), root=self.path, what="a run file", error=RunDirectoryError)
            with writing(current):
                os.replace(current, self.file(PREVIOUS_CHECKPOINT_FILE))
        self._write_bytes(CHECKPOINT_FILE, header + payload)

    # ------------------------------------------------------------ reading

    def read_run(self) -> RunConfig:
        """The configuration stored in ``run.json`` (as written by ``write_run``); a bad setting is named."""
        from evorobogami.evolution.run import RunConfig  # run.py imports this module: the config is read here

        path = self.file(RUN_FILE)
        document = read_user_json(path, what="run file", max_bytes=MAX_SMALL_FILE_BYTES, error=RunDirectoryError,
                                  root=self.path)
        if not isinstance(document, dict) or document.get("format") != RUN_FORMAT:
            raise RunDirectoryError(f"{path}: not an evolution run file")
        if document.get("format_version") != FORMAT_VERSION:
            raise RunDirectoryError(f"{path}: run file version {document.get('format_version')!r} is not supported "
                                    f"(this version reads {FORMAT_VERSION})")
        config = document.get("config")
        if not isinstance(config, dict):
            raise RunDirectoryError(f"{path}: the run file has no configuration")
        try:
            return RunConfig.from_dict(config)
        except RunConfigError as exc:
            raise RunDirectoryError(f"{path}: {exc}") from exc

    def read_archive(self) -> FinalArchive:
        """``archive.json``, its shape checked (elites with a cell in the grid and numbers where numbers belong)."""
        from evorobogami.evolution.archive import FinalArchiveError, read_final_archive

        path = self.file(ARCHIVE_FILE)
        document = read_user_json(path, what="final archive", max_bytes=MAX_LARGE_FILE_BYTES,
                                  error=RunDirectoryError, root=self.path)
        try:
            return read_final_archive(document)
        except FinalArchiveError as exc:
            raise RunDirectoryError(f"{path}: not a final archive ({exc})") from None

    def read_seeds(self) -> RunSeeds:
        """``seeds.json``: the initial population, human designs first, each with its origin."""
        from evorobogami.evolution.seeding import RunSeeds

        path = self.file(SEEDS_FILE)
        document = read_user_json(path, what="seeds file", max_bytes=MAX_LARGE_FILE_BYTES,
                                  error=RunDirectoryError, root=self.path)
        try:
            return RunSeeds.from_json(document)
        except ValueError as exc:  # FieldTypeError is one: the message names the field
            raise RunDirectoryError(f"{path}: not a seeds file ({exc})") from None

    def read_metrics(self, *, up_to: int | None = None) -> dict[str, np.ndarray]:
        """``metrics.csv`` (its first ``up_to`` bytes) as one float array per column; a bad row names its line."""
        path = self.file(METRICS_FILE)
        text = self.read_appended_text(METRICS_FILE, what="metrics file", up_to=up_to)
        rows = read_csv_rows(text, path=path, columns=METRIC_COLUMNS)
        values: dict[str, list[float]] = {column: [] for column in METRIC_COLUMNS}
        for line, row in rows:
            for column, cell in zip(METRIC_COLUMNS, row, strict=True):
                try:
                    values[column].append(float(cell))
                except ValueError:
                    raise RunDirectoryError(f"{path} line {line}: {column} is {cell[:40]!r}, not a number") from None
        return {column: np.array(column_values) for column, column_values in values.items()}

    def load_checkpoint(self, *, trust_pickle: bool = False) -> Checkpoint:
        """The newest usable checkpoint; an unusable newer one is named in the note (one line).

        Versions 1 and 2 (pickles) are read only with ``trust_pickle``; without it the first one met is
        refused (``PickleCheckpointError``), never skipped for an older one.
        """
        problems: list[str] = []
        for name in CHECKPOINT_FILES:
            path = self.file(name)
            if not os.path.lexists(path):
                if name in _NEWER_OF and os.path.lexists(self.file(_NEWER_OF[name])):
                    problems.append(f"{path} is missing")  # a crash between the two renames of a save
                continue
            try:
                state, config = _read_checkpoint(self, name, trust_pickle=trust_pickle)
            except PickleCheckpointError:
                raise
            except RunDirectoryError as exc:
                problems.append(str(exc))
                continue
            note = None
            if problems:
                note = (f"{'; '.join(problems)}; resuming from {name} instead (iteration {state.iteration}), "
                        "whose later iterations are redone with the same random draws")
            return Checkpoint(state, config=self._checkpoint_config(config), note=note)
        if not problems:
            raise RunDirectoryError(f"{self.file(CHECKPOINT_FILE)} is missing")
        if len(problems) == 1:
            raise RunDirectoryError(problems[0])
        raise RunDirectoryError(f"{problems[0]}; the previous one is unusable too ({'; '.join(problems[1:])})")

    def _checkpoint_config(self, config: dict[str, Any]) -> RunConfig:
        """A usable checkpoint's settings: bad ones are refused, not a reason to fall back to an older one."""
        from evorobogami.evolution.run import RunConfig

        try:
            return RunConfig.from_dict(config)
        except RunConfigError as exc:
            raise RunDirectoryError(f"{self}: its checkpoint holds bad settings ({exc})") from exc

    def _write_json(self, name: str, document: dict[str, Any]) -> None:
        text = json.dumps(nan_to_none(document), indent=1, allow_nan=False) + "\n"
        self._write_bytes(name, text.encode("utf-8"))

    def _write_bytes(self, name: str, data: bytes) -> None:
        with writing(self.file(name)):
            atomic_write_bytes(self.file(name), data, root=self.path, what="a run file", error=RunDirectoryError)


P = ParamSpec("P")
R = TypeVar("R")


@contextmanager
def campaign_folder_lock(out_dir: str | Path) -> Iterator[None]:
    """Hold a campaign's runs folder (``campaign.lock``), made if absent, for the ``with`` block; see ``lock``."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise RunDirectoryError(f"runs folder {out} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirectoryError(f"cannot make runs folder {out}: {exc.strerror or exc}") from exc
    with folder_lock(out, CAMPAIGN_LOCK, what="campaign's runs folder", error=RunDirectoryError):
        yield


def holding_campaign_lock(run_campaign: Callable[P, R]) -> Callable[P, R]:
    """``run_campaign(config, out_dir, ...)`` run while it holds ``out_dir``'s campaign lock: one writer at once."""
    @functools.wraps(run_campaign)
    def locked(*args: P.args, **kwargs: P.kwargs) -> R:
        out_dir = kwargs["out_dir"] if "out_dir" in kwargs else args[1]
        with campaign_folder_lock(out_dir):  # type: ignore[arg-type]
            return run_campaign(*args, **kwargs)

    return locked


def read_csv_rows(text: str, *, path: Path, columns: tuple[str, ...]) -> list[tuple[int, list[str]]]:
    """The rows after a header that must be ``columns``, with their line numbers; every problem names its line.

    A field over the csv module's limit (128 KB; a run writes a few dozen bytes) is a damaged file, not a crash.
    """
    rows: list[tuple[int, list[str]]] = []
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        if header is None or tuple(header) != columns:
            raise RunDirectoryError(f"{path} line 1: not the header of this file ({', '.join(columns[:3])}, ...)")
        for row in reader:
            if len(row) != len(columns):
                raise RunDirectoryError(f"{path} line {reader.line_num}: {len(row)} fields, not {len(columns)}")
            rows.append((reader.line_num, row))
    except csv.Error as exc:
        raise RunDirectoryError(f"{path} line {reader.line_num}: not a CSV row ({exc})") from exc
    return rows


def _metrics_header() -> bytes:
    return (",".join(METRIC_COLUMNS) + "\n").encode()


def _format_cell(value: Any) -> str:
    # repr() of a float is the shortest string that reads back to the same bits.
    return repr(float(value)) if isinstance(value, float) else str(value)


def _trust_message(path: Path, version: int) -> str:
    return (f"{path} is a version {version} checkpoint, a Python pickle, which can run any code when it is "
            "read; resume with --trust-pickle only if you trust whoever made this run folder")


def _read_checkpoint(folder: RunFolder, name: str, *, trust_pickle: bool) -> tuple[RunState, dict[str, Any]]:
    path = folder.file(name)
    data = folder.read_bytes(name, what="checkpoint")
    version, payload = _verified_payload(path, data)
    if version in PICKLE_CHECKPOINT_VERSIONS:
        if not trust_pickle:
            raise PickleCheckpointError(_trust_message(path, version))
        return _read_pickle_checkpoint(path, payload)
    return _read_data_checkpoint(path, payload)


def _verified_payload(path: Path, data: bytes) -> tuple[int, bytes]:
    """The checkpoint's version and payload after checking the header's length and sha256 (version 1: bare)."""
    if not data.startswith(CHECKPOINT_MAGIC):
        if data.startswith(_PICKLE_MAGIC):
            return 1, data  # version 1, written before checkpoints carried a checksum
        raise RunDirectoryError(f"{path}: not an evolution checkpoint")
    header, _, payload = data.partition(b"\n")
    try:
        _, version, length, digest = header.decode("ascii").split(" ")
        version_number, expected_length = int(version), int(length)
    except (UnicodeDecodeError, ValueError) as exc:
        raise RunDirectoryError(f"{path}: damaged checkpoint (unreadable header)") from exc
    if version_number not in (*PICKLE_CHECKPOINT_VERSIONS, CHECKPOINT_VERSION):
        raise RunDirectoryError(f"{path}: checkpoint version {version_number} is not supported "
                                f"(this version reads {CHECKPOINT_VERSION})")
    if len(payload) != expected_length:
        raise RunDirectoryError(f"{path}: damaged checkpoint ({len(payload)} bytes, its header says {expected_length})")
    if hashlib.sha256(payload).hexdigest() != digest:
        raise RunDirectoryError(f"{path}: damaged checkpoint (its sha256 does not match)")
    return version_number, payload


def _read_data_checkpoint(path: Path, payload: bytes) -> tuple[RunState, dict[str, Any]]:
    """Version 3: an .npz of plain arrays (no object arrays: ``allow_pickle=False``) and a JSON document."""
    from evorobogami.evolution.archive import ArchiveStateError, restore_archive
    from evorobogami.evolution.lineage import LineageState

    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
            for info in npz.zip.infolist():  # sizes first: a crafted member must not be inflated into memory
                if info.file_size > MAX_LARGE_FILE_BYTES:
                    raise RunDirectoryError(f"{path}: damaged checkpoint (member {info.filename} is too large)")
            arrays = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RunDirectoryError(f"{path}: damaged checkpoint ({exc})") from exc
    raw = arrays.pop(_DOCUMENT_ARRAY, None)
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise RunDirectoryError(f"{path}: damaged checkpoint (no document)")
    text = decode_user_text(raw.tobytes(), where=f"checkpoint {path}", error=RunDirectoryError)
    document = parse_user_json(text, where=f"checkpoint {path}", error=RunDirectoryError)
    if not isinstance(document, dict) or document.get("format") != CHECKPOINT_FORMAT:
        raise RunDirectoryError(f"{path}: not an evolution checkpoint")
    try:
        archive = restore_archive(document["archive"], arrays)
        lineage = document.get("lineage")
        lineage_state = None if lineage is None else LineageState.from_data(lineage, arrays)
        return _run_state(document, archive, lineage_state), _config_of(document)
    except (ArchiveStateError, KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        # OverflowError: a generator state edited to a number numpy's uint64 words cannot hold
        raise RunDirectoryError(f"{path}: damaged checkpoint (bad field {exc})") from exc


def _read_pickle_checkpoint(path: Path, payload: bytes) -> tuple[RunState, dict[str, Any]]:
    """Versions 1 and 2, for a caller that trusts the folder (see the module docstring)."""
    try:
        document = pickle.loads(payload)
    except Exception as exc:  # a version-1 checkpoint has no checksum: unpickling damaged bytes fails in many ways
        raise RunDirectoryError(f"{path}: damaged checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(document, dict) or document.get("format") != CHECKPOINT_FORMAT:
        raise RunDirectoryError(f"{path}: not an evolution checkpoint")
    try:
        return _run_state(document, document["archive"], document.get("lineage")), _config_of(document)
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise RunDirectoryError(f"{path}: damaged checkpoint (bad field {exc})") from exc


def _config_of(document: dict[str, Any]) -> dict[str, Any]:
    config = document.get("config")
    if not isinstance(config, dict):
        raise ValueError("'config'")
    return config


def whole_number(value: Any, what: str) -> int:
    """``value`` if it is a JSON whole number of at least 0 (not a bool), else ValueError naming ``what``."""
    if not is_whole(value) or value < 0:
        raise ValueError(f"{what} {value!r} is not a whole number")
    return value


def _whole(document: dict[str, Any], key: str) -> int:
    return whole_number(document[key], repr(key))


def _run_state(document: dict[str, Any], archive: GridArchive, lineage: LineageState | None) -> RunState:
    rng = np.random.default_rng()
    rng.bit_generator.state = document["rng_state"]
    wall = document["wall_seconds"]
    if not is_number(wall, finite=False):
        raise ValueError("'wall_seconds'")
    return RunState(
        archive=archive,
        rng=rng,
        iteration=_whole(document, "iteration"),
        evaluations=_whole(document, "evaluations"),
        failed_evaluations=_whole(document, "failed_evaluations"),
        metrics_offset=_whole(document, "metrics_offset"),
        wall_seconds=float(wall),
        lineage=lineage,
    )
