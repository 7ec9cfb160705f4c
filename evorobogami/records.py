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

import json
import os
import stat
from pathlib import Path

from evorobogami.files import ErrorFactory

_SNIFF_BYTES = 4096


def _markers() -> tuple[dict[str, str], frozenset[str], tuple[str, ...]]:
    """(marker file or folder name -> kind of folder it marks, names of record files, JSON formats of record)."""
    from evorobogami.evolution.run_folder import ARCHIVE_FORMAT, CAMPAIGN_FILE, RUN_FILE, RUN_FILES, RUN_FORMAT
    from evorobogami.study.log import EVENTS_FILE
    from evorobogami.study.registry import ERRORS_LOG, PARTICIPANTS_DIR, REGISTRY_FILE, REGISTRY_LOCK, SESSION_LOCK

    folders = {REGISTRY_FILE: "study data folder", PARTICIPANTS_DIR: "study data folder", RUN_FILE: "run folder",
               CAMPAIGN_FILE: "campaign's runs folder"}
    names = frozenset({*RUN_FILES, CAMPAIGN_FILE, EVENTS_FILE, REGISTRY_FILE, REGISTRY_LOCK, SESSION_LOCK,
                       ERRORS_LOG})
    return folders, names, (RUN_FORMAT, ARCHIVE_FORMAT)


def record_folder(path: Path) -> tuple[Path, str] | None:
    """The data, run or campaign folder that ``path`` is or lies in (and its kind), None if none."""
    folders, _names, _formats = _markers()
    probe = Path(os.path.abspath(path))
    for folder in (probe, *probe.parents):
        for marker, kind in folders.items():
            if os.path.lexists(folder / marker):
                return folder, kind
    return None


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
    except OSError:
        return False
    if head.startswith(b"evorobogami-checkpoint "):
        return True
    first = head.split(b"\n", 1)[0]
    try:
        line = json.loads(first)
        if isinstance(line, dict) and isinstance(line.get("event"), str) and isinstance(line.get("time"), str):
            return True  # a capture log or a registry (one JSON event per line)
    except ValueError:
        pass
    text = head.decode("utf-8", errors="replace")
    return any(f'"format": "{name}"' in text for name in formats)


def refuse_output_over_records(out: str | Path, *, force: bool, error: ErrorFactory, option: str = "--out") -> None:
    """``error(one line)`` if ``out`` lies in a folder of record or replaces a file of record (unless ``force``)."""
    if force:
        return
    out = Path(out)
    found = record_folder(out if out.is_dir() and not out.is_symlink() else out.parent)
    if found is not None:
        folder, kind = found
        raise error(f"{option} {out} is inside the {kind} {folder}, whose files are data of record; "
                    "choose another place (or pass --force)")
    if is_record_file(out):
        raise error(f"{option} {out} holds data this tool saved; choose another file (or pass --force to replace it)")
