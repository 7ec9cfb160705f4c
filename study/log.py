"""The append-only capture log: one JSON event per line, ``{"event": ..., "time": ISO 8601 UTC, ...}``.

Why it survives a kill -9: each append is a single ``os.write`` on a file
opened with ``O_APPEND`` (no Python-side buffer to lose) followed by
``os.fsync`` before ``append`` returns, and the folder is fsynced when the file
is created, so a completed append is on disk. The one thing a crash can leave is
a truncated last line; the reader reports it and skips it, and the next writer
first ends that line so new events never get glued to it. Nothing is ever
rewritten or deleted. Within a data folder (``root``) no link is followed, to the
log or to a folder on the way to it (``evorobogami.files.open_in_folder``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from evorobogami.files import fsync_dir, nan_to_none, open_in_folder, read_user_bytes
from evorobogami.study.errors import LogFormatError, StorageError, StudyError
from evorobogami.study.events import Event, format_version_problem, parse_event

EVENTS_FILE = "events.jsonl"
# A participant's log is a few hundred KB after a full session; a file far past that is not one.
MAX_LOG_BYTES = 256 * 1024 * 1024


def utc_now_iso() -> str:
    """Now, as ISO 8601 UTC with microseconds (the log's timestamp form)."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def iso_to_epoch(text: str) -> float:
    return datetime.fromisoformat(text).timestamp()


class CaptureLog:
    """An open append-only JSONL log. Use ``CaptureLog.open(path)``; the caller holds the participant lock."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    @classmethod
    def open(cls, path: str | Path, *, root: str | Path | None = None) -> CaptureLog:
        """Open (create) the log for appending; ``root``: the data folder, inside which no link is followed."""
        path = Path(path)
        created = not os.path.lexists(path)
        flags = os.O_RDWR | os.O_APPEND | os.O_CREAT
        try:
            if root is None:
                fd = os.open(path, flags | os.O_CLOEXEC, 0o644)
            else:
                fd = open_in_folder(path, flags, root=root, what="the capture log", error=StudyError)
        except OSError as exc:
            raise StudyError(f"cannot open capture log {path}: {exc.strerror or exc}") from exc
        log = cls(path, fd)
        if created:
            fsync_dir(path.parent)
        elif not _ends_with_newline(fd):
            log._write(b"\n", durable=True)
        return log

    def append(self, event: Event, *, durable: bool = True) -> Event:
        """Append one event (stamped with the time now unless it has one) and return it; durable: fsync first."""
        return self.append_many([event], durable=durable)[0]

    def append_many(self, events: Iterable[Event], *, durable: bool = True) -> list[Event]:
        """Append several events in one write (one fsync), so a crash keeps all or none of them."""
        now = utc_now_iso()
        stamped = [event.stamped(now) for event in events]
        data = "".join(
            json.dumps(nan_to_none(event.to_json()), allow_nan=False, ensure_ascii=False) + "\n" for event in stamped
        )
        self._write(data.encode("utf-8"), durable=durable)
        return stamped

    def _write(self, data: bytes, *, durable: bool) -> None:
        if self._fd is None:
            raise StudyError(f"capture log {self.path} is closed")
        view = memoryview(data)
        try:
            while view:
                written = os.write(self._fd, view)
                view = view[written:]
            if durable:
                os.fsync(self._fd)
        except OSError as exc:
            raise StorageError(f"cannot write capture log {self.path}: {exc.strerror or exc}") from exc

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _ends_with_newline(fd: int) -> bool:
    size = os.fstat(fd).st_size
    return size == 0 or os.pread(fd, 1, size - 1) == b"\n"


def read_events(path: str | Path, *, root: str | Path | None = None) -> tuple[list[dict[str, Any]], list[str]]:
    """Every well-formed event of a log, in order, and one warning per bad line (skipped). No file: no events."""
    numbered, warnings = read_numbered_events(path, root=root)
    return [event for _line, event in numbered], warnings


def read_numbered_events(path: str | Path, *, root: str | Path | None = None,
                         ) -> tuple[list[tuple[int, dict[str, Any]]], list[str]]:
    """As ``read_events``, each event with its line number (for messages about its content).

    ``root``: the data folder the log is in; a link inside it is refused (StudyError), never followed.
    """
    path = Path(path)
    if not os.path.lexists(path):
        return [], []
    # A FIFO or a device in the log's place is refused before it is opened (opening one could wait for ever).
    data = read_user_bytes(path, what="capture log", max_bytes=MAX_LOG_BYTES, error=StudyError, root=root)
    lines = data.split(b"\n")
    events: list[tuple[int, dict[str, Any]]] = []
    warnings: list[str] = []
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        unterminated = number == len(lines)
        problem = _line_problem(raw)
        if problem is None:
            events.append((number, json.loads(raw)))
        elif unterminated:
            warnings.append(f"{path} line {number}: truncated last line (a crash while writing?), skipped: {problem}")
        else:
            warnings.append(f"{path} line {number}: {problem}, skipped")
    return events, warnings


def _line_problem(raw: bytes) -> str | None:
    try:
        record = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        return "not UTF-8 text"
    except json.JSONDecodeError as exc:
        return f"not valid JSON ({exc.msg} at column {exc.colno})"
    if not isinstance(record, dict):
        return "not a JSON object"
    if not isinstance(record.get("event"), str) or not isinstance(record.get("time"), str):
        return "missing its 'event' or 'time' field"
    return None


@dataclass
class LogContents:
    """A log's events, typed and in order, each with its line number, and one warning per line skipped."""

    events: list[tuple[int, Event]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def read_log(path: str | Path, *, root: str | Path | None = None) -> LogContents:
    """Every event of a capture log (or registry) through ``events.parse_event``; damaged lines are skipped.

    LogFormatError if a ``session_start`` names a format version this code cannot read (nothing is half-read).
    ``root``: the data folder, inside which no link is followed (see ``read_numbered_events``).
    """
    path = Path(path)
    numbered, warnings = read_numbered_events(path, root=root)
    contents = LogContents(warnings=warnings)
    for line, data in numbered:
        try:
            event = parse_event(data)
        except ValueError as exc:  # EventError and DesignError name the field
            contents.warnings.append(f"{path} line {line} ({data['event']} event): {exc}, skipped")
            continue
        problem = format_version_problem(event)
        if problem is not None:
            raise LogFormatError(f"capture log {path} line {line}: {problem}")
        contents.events.append((line, event))
    return contents
