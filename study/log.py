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
import stat
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from evorobogami.files import file_kind, fsync_dir, nan_to_none, open_in_folder, refuse_links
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


# Logs are read a block at a time, so a long log (100,000 events, 138 MB) never sits in memory whole.
_READ_BLOCK = 1024 * 1024


class LogFollower:
    """Reads a log from where it last stopped: each ``read_new()`` parses only the lines appended since.

    A block at a time (bounded memory, however long the log). A line not yet ended by a newline is kept back
    (it may be mid-write) and read with the rest of it next time; ``pending`` says one is there, so that a
    reader that stops now can report it as a truncated last line. A log replaced by another file or cut
    shorter is read again from its start (``restarted`` is set). No link below ``root`` is followed, and a
    FIFO or device in the log's place is refused, never opened for reading.
    """

    def __init__(self, path: str | Path, *, root: str | Path | None = None, what: str = "capture log") -> None:
        self.path = Path(path)
        self.root = root
        self.what = what
        self.restarted = False
        self._reset()

    def _reset(self) -> None:
        self.offset = 0  # bytes consumed, up to the end of the last whole line
        self.line = 0  # lines consumed
        self._identity: tuple[int, int] | None = None
        self._pending = b""

    @property
    def pending(self) -> bytes:
        """The start of a line not ended yet (empty if the log ends with a newline)."""
        return self._pending

    def read_new(self) -> Iterator[tuple[int, bytes]]:
        """(line number, raw line without its newline) of each whole line appended since the last call.

        The file is checked and opened now (so ``restarted`` is known before the first line is taken); the lines
        are read a block at a time as they are taken. StudyError for a link, a FIFO, a device or a folder.
        """
        self.restarted = False
        if not os.path.lexists(self.path):
            if self._identity is not None:
                self._reset()
                self.restarted = True
            return iter(())
        # The kind and the links are checked as for any file read (read_user_bytes), then the file is opened
        # without waiting (O_NONBLOCK) and read from where the last call stopped.
        read_user_bytes_checks(self.path, what=self.what, root=self.root)
        nofollow = os.O_NOFOLLOW if self.root is not None else 0
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | nofollow)
        except OSError as exc:
            raise StudyError(f"cannot read {self.what} {self.path}: {exc.strerror or exc}") from exc
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise StudyError(f"cannot read {self.what} {self.path}: it is not a regular file")
            if info.st_size > MAX_LOG_BYTES:
                raise StudyError(f"{self.what} {self.path} is over the limit of {MAX_LOG_BYTES // (1024 * 1024)} MB")
        except BaseException:
            os.close(fd)
            raise
        identity = (info.st_dev, info.st_ino)
        if self._identity is not None and (identity != self._identity
                                           or info.st_size < self.offset + len(self._pending)):
            self._reset()
            self.restarted = True
        self._identity = identity
        return self._lines(fd)

    def _lines(self, fd: int) -> Iterator[tuple[int, bytes]]:
        try:
            position = self.offset + len(self._pending)
            while True:
                block = os.pread(fd, _READ_BLOCK, position)
                if not block:
                    break
                position += len(block)
                data = self._pending + block
                *whole, self._pending = data.split(b"\n")
                for raw in whole:
                    self.line += 1
                    self.offset += len(raw) + 1
                    yield self.line, raw
        except OSError as exc:
            raise StudyError(f"cannot read {self.what} {self.path}: {exc.strerror or exc}") from exc
        finally:
            os.close(fd)


def read_user_bytes_checks(path: Path, *, what: str, root: str | Path | None) -> None:
    """What ``read_user_bytes`` checks before it opens a file (no link below ``root``, a regular file), alone."""
    if root is not None:
        refuse_links(path, root=root, what=what, error=StudyError)
    try:
        info = os.lstat(path) if root is not None else os.stat(path)
    except OSError as exc:
        raise StudyError(f"cannot read {what} {path}: {exc.strerror or exc}") from exc
    if not stat.S_ISREG(info.st_mode):
        raise StudyError(f"cannot read {what} {path}: it is {file_kind(info.st_mode)}, not a file")


def numbered_lines(lines: Iterable[tuple[int, bytes]], path: Path,
                   warnings: list[str]) -> Iterator[tuple[int, dict[str, Any]]]:
    """The well-formed events among a follower's new lines; a bad line is a warning in ``warnings``, skipped."""
    for number, raw in lines:
        if not raw.strip():
            continue
        problem = _line_problem(raw)
        if problem is None:
            yield number, json.loads(raw)
        else:
            warnings.append(f"{path} line {number}: {problem}, skipped")


def truncated_warning(follower: LogFollower) -> str | None:
    """The warning for a damaged last line with no newline (a crash while writing?), or None."""
    raw = follower.pending
    if not raw.strip():
        return None
    problem = _line_problem(raw)
    if problem is None:
        return None
    return (f"{follower.path} line {follower.line + 1}: truncated last line (a crash while writing?), skipped: "
            f"{problem}")


def last_line(follower: LogFollower) -> Iterator[tuple[int, dict[str, Any]]]:
    """A last line with no newline that is a whole event all the same (a log edited by hand), for a reader that
    has read to the end; a damaged one is ``truncated_warning``'s."""
    raw = follower.pending
    if raw.strip() and _line_problem(raw) is None:
        yield follower.line + 1, json.loads(raw)


def read_numbered_events(path: str | Path, *, root: str | Path | None = None, what: str = "capture log",
                         ) -> tuple[list[tuple[int, dict[str, Any]]], list[str]]:
    """As ``read_events``, each event with its line number (for messages about its content).

    ``root``: the data folder the log is in; a link inside it is refused (StudyError), never followed.
    """
    warnings: list[str] = []
    follower = LogFollower(path, root=root, what=what)
    events = list(numbered_lines(follower.read_new(), follower.path, warnings))
    events += last_line(follower)
    truncated = truncated_warning(follower)
    if truncated is not None:
        warnings.append(truncated)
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


def typed_events(numbered: Iterable[tuple[int, dict[str, Any]]], *, path: Path, what: str,
                 warnings: list[str]) -> Iterator[tuple[int, Event]]:
    """Each line's event through ``events.parse_event``; a damaged one is a warning, skipped.

    LogFormatError if a ``session_start`` names a format version this code cannot read.
    """
    for line, data in numbered:
        try:
            event = parse_event(data)
        except ValueError as exc:  # EventError and DesignError name the field
            warnings.append(f"{path} line {line} ({data['event']} event): {exc}, skipped")
            continue
        problem = format_version_problem(event)
        if problem is not None:
            raise LogFormatError(f"{what} {path} line {line}: {problem}")
        yield line, event


def iter_log(path: str | Path, *, root: str | Path | None = None, what: str = "capture log",
             warnings: list[str]) -> Iterator[tuple[int, Event]]:
    """``read_log``'s events one at a time, in bounded memory (a block of the file at a time); its warnings are
    appended to ``warnings`` as they are met (the truncated last line's once the file has been read)."""
    path = Path(path)
    follower = LogFollower(path, root=root, what=what)
    yield from typed_events(numbered_lines(follower.read_new(), path, warnings), path=path, what=what,
                            warnings=warnings)
    yield from typed_events(last_line(follower), path=path, what=what, warnings=warnings)
    truncated = truncated_warning(follower)
    if truncated is not None:
        warnings.append(truncated)


def read_log(path: str | Path, *, root: str | Path | None = None, what: str = "capture log") -> LogContents:
    """Every event of a capture log (or registry) through ``events.parse_event``; damaged lines are skipped.

    LogFormatError if a ``session_start`` names a format version this code cannot read (nothing is half-read).
    ``root``: the data folder, inside which no link is followed (see ``read_numbered_events``).
    """
    contents = LogContents()
    contents.events = list(iter_log(path, root=root, what=what, warnings=contents.warnings))
    return contents
