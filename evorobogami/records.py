"""What this tool keeps as data of record, so that no output (``--out``) lands on it without ``--force``.

Data of record: a study's data folder (``registry.jsonl``, ``participants/``),
a run folder (``run.json``, its checkpoints, ...) and a campaign's runs folder
(``campaign.json``). An output path inside one of them, or a file in an output's
place that this tool wrote as data (known by its name, or by its content: a
checkpoint's header, a run or archive file's ``format``, a capture-log line),
is refused with one line unless the user passes ``--force``. Outputs that are
themselves derived (an exported dataset, a report, a picture) may be replaced.
The names are read from the packages that own them, when first needed.
"""

from __future__ import annotations

import io
import json
import os
import stat
from pathlib import Path

from evorobogami.files import ErrorFactory, refuse_special_output

_SNIFF_BYTES = 4096
# A capture log's first line (a session_start with a long consent text, a config) may be far longer than the
# sniff: it is read on to its end, up to this much. A line longer still that starts as a log line does is
# taken for one (refusing too much costs a --force; replacing a log costs the data).
_FIRST_LINE_BYTES = 16 * 1024 * 1024
_LOG_LINE_START = b'{"event": "'
STUDY_FOLDER_KINDS = ("study data folder", "participant's folder")


def _markers() -> tuple[dict[str, str], frozenset[str], tuple[str, ...]]:
    """(marker file or folder name -> kind of folder it marks, names of record files, JSON formats of record)."""
    from evorobogami.evolution.run_folder import (
        ARCHIVE_FORMAT,
        CAMPAIGN_FILE,
        CAMPAIGN_LOCK,
        RUN_FILE,
        RUN_FILES,
        RUN_FORMAT,
        RUN_LOCK,
    )
    from evorobogami.study.log import EVENTS_FILE
    from evorobogami.study.registry import ERRORS_LOG, PARTICIPANTS_DIR, REGISTRY_FILE, REGISTRY_LOCK, SESSION_LOCK

    folders = {REGISTRY_FILE: "study data folder", PARTICIPANTS_DIR: "study data folder",
               EVENTS_FILE: "participant's folder", SESSION_LOCK: "participant's folder", RUN_FILE: "run folder",
               CAMPAIGN_FILE: "campaign's runs folder"}
    names = frozenset({*RUN_FILES, CAMPAIGN_FILE, RUN_LOCK, CAMPAIGN_LOCK, EVENTS_FILE, REGISTRY_FILE, REGISTRY_LOCK,
                       SESSION_LOCK, ERRORS_LOG})
    return folders, names, (RUN_FORMAT, ARCHIVE_FORMAT)


def _candidates(path: Path) -> list[Path]:
    """``path`` as typed (made absolute) and with every link resolved: a link to a data folder is judged by it."""
    typed = Path(os.path.abspath(path))
    real = Path(os.path.realpath(path))
    return [typed] if real == typed else [typed, real]


def record_folder(path: Path) -> tuple[Path, str] | None:
    """The data, run or campaign folder that ``path`` is or lies in (and its kind), None if none.

    Links on the way are followed too: an ``--out`` through a link to a folder inside a data folder lands there.
    """
    folders, _names, _formats = _markers()
    for probe in _candidates(path):
        for folder in (probe, *probe.parents):
            for marker, kind in folders.items():
                if os.path.lexists(folder / marker):
                    return folder, kind
    return None


def refuse_run_inside_study(out: str | Path, *, force: bool, error: ErrorFactory, option: str = "--out") -> None:
    """``error(one line)`` if a run or runs folder ``out`` lies in a study's data folder or a participant's folder.

    A run folder may sit inside a campaign's runs folder (that is where ``experiment`` puts them), so only the
    study's folders are refused here; ``--force`` writes there all the same.
    """
    if force:
        return
    found = record_folder(Path(out))
    if found is not None and found[1] in STUDY_FOLDER_KINDS:
        folder, kind = found
        raise error(f"{option} {out} is inside the {kind} {folder}, whose files are data of record; "
                    "choose another place (or pass --force)")


def _first_line(handle: io.BufferedReader, head: bytes) -> bytes | None:
    """The file's first line (``head`` is its start), read on past the sniff; None if longer than the bound."""
    if b"\n" in head or len(head) < _SNIFF_BYTES:
        return head.split(b"\n", 1)[0]
    chunks, size = [head], len(head)
    while size < _FIRST_LINE_BYTES:
        chunk = handle.read(1024 * 1024)
        if not chunk:
            break
        end = chunk.find(b"\n")
        if end >= 0:
            chunks.append(chunk[:end])
            return b"".join(chunks)
        chunks.append(chunk)
        size += len(chunk)
    return b"".join(chunks) if size < _FIRST_LINE_BYTES else None


def _csv_headers() -> tuple[bytes, ...]:
    from evorobogami.evolution.lineage import LINEAGE_COLUMNS
    from evorobogami.evolution.run_folder import METRIC_COLUMNS

    return tuple(",".join(columns).encode() for columns in (METRIC_COLUMNS, LINEAGE_COLUMNS))


def _is_seeds_file(head: bytes) -> bool:
    """``seeds.json`` as ``RunFolder.write_seeds`` writes it: its first keys, in order, then the population."""
    text = head.decode("utf-8", errors="replace")
    keys = ('"env":', '"humans":', '"max_per_participant":')
    return text.lstrip().startswith("{") and all(key in text for key in keys) and (
        '"population":' in text or len(head) >= _SNIFF_BYTES)


def is_record_file(path: Path) -> bool:
    """Whether the file at ``path`` is data this tool keeps (by name or by content); False if there is none."""
    _folders, names, formats = _markers()
    try:
        info = os.lstat(path)
    except OSError:
        return False
    if not stat.S_ISREG(info.st_mode):
        return False
    if path.name in names:
        return True
    try:
        with open(path, "rb") as handle:
            head = handle.read(_SNIFF_BYTES)
            first = _first_line(handle, head)
    except OSError:
        return False
    if head.startswith(b"evorobogami-checkpoint "):
        return True
    if first is None:
        return head.startswith(_LOG_LINE_START)
    if first.rstrip(b"\r") in _csv_headers():
        return True  # metrics.csv or lineage.csv under another name
    try:
        line = json.loads(first)
        if isinstance(line, dict) and isinstance(line.get("event"), str) and isinstance(line.get("time"), str):
            return True  # a capture log or a registry (one JSON event per line)
    except ValueError:
        pass
    if _is_seeds_file(head):
        return True
    text = head.decode("utf-8", errors="replace")
    return any(f'"format": "{name}"' in text for name in formats)


def refuse_output_over_records(out: str | Path, *, force: bool, error: ErrorFactory, option: str = "--out",
                               folder: bool = False) -> None:
    """``error(one line)`` if ``out`` lies in a folder of record or replaces a file of record (unless ``force``).

    First, ``--force`` or not: ``out`` must be absent or a regular file (``folder``: a folder), never a device,
    a FIFO or a socket (``evorobogami.files.refuse_special_output``).
    """
    refuse_special_output(out, option=option, error=error, folder=folder)
    if force:
        return
    out = Path(out)
    found = record_folder(out if out.is_dir() else out.parent)  # a link to a folder: judged where it leads
    if found is not None:
        record, kind = found
        raise error(f"{option} {out} is inside the {kind} {record}, whose files are data of record; "
                    "choose another place (or pass --force)")
    if is_record_file(out):
        raise error(f"{option} {out} holds data this tool saved; choose another file (or pass --force to replace it)")
