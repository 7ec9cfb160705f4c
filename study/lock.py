"""The participant's session lock: an flock on ``session.lock`` that also says who holds it and since when.

The holder writes ``{"pid": ..., "host": ..., "since": ISO 8601 UTC}`` into the
file right after it takes the flock (and empties it on release), so another
connection with the same ID can say "P07 is open in another connection since
16:40" and, on request, ask that process to end (``take_over``, which
``protocol.take_over_session`` calls before it opens the session).
The flock is the truth about whether the session is held; the file's content
only says by whom. The lock goes with its process, however it ends. Inside
the data folder (``root``) the lock file is never reached through a link,
and a folder in its place is refused, not waited on.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import socket
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from evorobogami.files import open_lock_file as _open_lock_file
from evorobogami.files import read_user_bytes
from evorobogami.study.errors import SessionLockedError, StudyError

# A probe holds the flock (shared) for microseconds; an opener retries for this long before saying "locked".
_LOCK_RETRY_S = 0.25
# A holder writes its pid just after taking the flock; a probe waits this long for it.
_HOLDER_WRITE_WAIT_S = 1.0
_MAX_RECORD_BYTES = 4096  # a holder record is one short JSON line


@dataclass(frozen=True)
class LockHolder:
    """The process that holds a participant's session; ``since``: an aware datetime. None: not known (not written)."""

    pid: int | None
    host: str | None
    since: datetime | None

    @property
    def on_this_host(self) -> bool:
        return self.host == socket.gethostname()

    def alive(self) -> bool:
        """Whether that process still exists (and is one this user may signal). False on another host."""
        if self.pid is None or not self.on_this_host:
            return False
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def open_lock_file(path: Path, flags: int, *, root: Path | None) -> int:
    """A descriptor on a lock file: inside ``root`` no link is followed; a folder, a FIFO or a device in its place
    is refused (``evorobogami.files.open_lock_file``), never waited on nor used as a lock. ``flags`` with
    ``O_CREAT``: made if absent (read-write), else opened read-only.

    Shared by the session lock and the registry lock (``study.registry``).
    """
    return _open_lock_file(path, root=root, what="a lock file", error=StudyError, create=bool(flags & os.O_CREAT))


def acquire(path: Path, *, root: Path | None = None) -> int | None:
    """The descriptor holding ``path``'s flock (and our pid written in it), or None if another process holds it."""
    fd = open_lock_file(path, os.O_RDWR | os.O_CREAT, root=root)
    deadline = time.monotonic() + _LOCK_RETRY_S
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() > deadline:
                os.close(fd)
                return None
            time.sleep(0.02)
    since = datetime.now().astimezone().isoformat(timespec="seconds")
    record = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": since}).encode()
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, record + b"\n", 0)
    except OSError:
        pass  # who holds it is only for messages; the flock is what counts
    return fd


def take(path: Path, participant_id: str, *, root: Path) -> int:
    """The descriptor holding the session lock ``path``; SessionLockedError saying who holds it if another does."""
    fd = acquire(path, root=root)
    if fd is None:
        raise locked_error(participant_id, holder(path, root=root))
    return fd


def locked_error(participant_id: str, found: LockHolder | None) -> SessionLockedError:
    """The one line a second connection sees: who has ``participant_id`` open, since when, which process."""
    since = "" if found is None or found.since is None else f" since {found.since.astimezone():%H:%M}"
    process = "" if found is None or found.pid is None else f" (process {found.pid})"
    return SessionLockedError(
        f"{participant_id} is open in another connection{since}{process}; close that one first or take it over",
        participant_id=participant_id, pid=None if found is None else found.pid,
        since=None if found is None else found.since,
    )


def take_over(path: Path, participant_id: str, *, root: Path, timeout_s: float) -> None:
    """Ask the process holding the session lock ``path`` to end, and wait until it has let go.

    The holder (a process on this host whose pid is in the lock file and alive) is sent SIGTERM, so it can
    save and exit; this waits up to ``timeout_s`` for its lock to be released. Returns at once if nobody holds
    it. SessionLockedError (with the holder's pid and since) if the holder cannot be signalled or does not let go.
    """
    found = holder(path, root=root)
    if found is None:
        return
    if not found.alive():
        raise locked_error(participant_id, found)
    try:
        os.kill(found.pid, signal.SIGTERM)  # type: ignore[arg-type]  # alive() means pid is known
    except ProcessLookupError:
        pass  # it ended by itself meanwhile
    except PermissionError as exc:
        raise SessionLockedError(
            f"{participant_id} is open in another connection run by another user (process {found.pid}); "
            "it cannot be taken over from here", participant_id=participant_id, pid=found.pid, since=found.since,
        ) from exc
    deadline = time.monotonic() + timeout_s
    while holder(path, root=root) is not None:
        if time.monotonic() > deadline:
            raise SessionLockedError(
                f"{locked_error(participant_id, found)} (it did not close within {timeout_s:g} s of being asked to)",
                participant_id=participant_id, pid=found.pid, since=found.since,
            )
        time.sleep(0.05)


def release(fd: int) -> None:
    """Empty the holder record and drop the flock (closing the descriptor drops it)."""
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
    os.close(fd)


def holder(path: Path, *, root: Path | None = None) -> LockHolder | None:
    """Who holds ``path``'s flock, without taking it; None if nobody does (or the file does not exist)."""
    if not os.path.lexists(path):
        return None
    try:
        fd = open_lock_file(path, os.O_RDONLY, root=root)
    except StudyError as exc:
        if not os.path.lexists(path):
            return None  # removed meanwhile
        raise exc
    try:
        deadline = time.monotonic() + _HOLDER_WRITE_WAIT_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                pass
            else:
                return None  # nobody holds it (the shared probe is dropped when fd closes)
            found = _read_holder(path, root)
            if found is not None and found.alive():
                return found
            if time.monotonic() > deadline:
                return found or LockHolder(pid=None, host=None, since=None)
            time.sleep(0.02)  # the holder has the flock but has not written its pid yet
    finally:
        os.close(fd)


def recorded_holder(path: Path, *, root: Path | None = None) -> LockHolder | None:
    """What the lock file says about its holder, taking no lock at all (for the read-only monitor); None: nothing.

    The record outlives a holder killed with SIGKILL: check ``alive()`` (and, to be sure, the kernel's lock table).
    """
    return _read_holder(path, root)


def _read_holder(path: Path, root: Path | None) -> LockHolder | None:
    try:
        raw = read_user_bytes(path, what="lock file", max_bytes=_MAX_RECORD_BYTES, error=StudyError, root=root)
        data = json.loads(raw.decode("utf-8"))
        return LockHolder(pid=int(data["pid"]), host=str(data["host"]), since=datetime.fromisoformat(data["since"]))
    except (StudyError, ValueError, KeyError, TypeError):
        return None
