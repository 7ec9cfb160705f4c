"""One helper per file job shared by every package: reading a file a user hands over, atomic writes, NaN to None.

Reading a user file (a design, a study config, a replay script, a design
dataset, a campaign TOML) can fail in many ways that are the user's doing: the
path is a folder, a FIFO or a device (reading it would block or never end), the
file is huge, it is not UTF-8 (UTF-16 with a BOM, random bytes), it is not
JSON/TOML, or it is nested so deeply that the parser recurses out. Each of
these becomes the caller's package error (``error``) with one line naming the
file and the problem, so a CLI prints that line and exits 2. ``sim`` may use
this module: it belongs to the top-level package, not to another product
package, and imports nothing of theirs.

Data of record (a study's data folder, a run folder) is opened as SQLite
opens its files: ``root`` names the folder, and no symbolic link inside it is
followed, neither a file nor a folder on the way to it (``refuse_links``,
``open_in_folder``, and ``read_user_bytes`` / ``atomic_write_bytes`` with
``root``): a link planted there could otherwise make a write land outside the
folder, or make one participant's log be read as another's.
"""

from __future__ import annotations

import errno
import fcntl
import json
import math
import os
import secrets
import socket
import stat
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from evorobogami.errors import EvorobogamiError

ErrorFactory = Callable[[str], Exception]


class FileRefusedError(EvorobogamiError):
    """A path refused before anything was read or written (a link in a data folder); the CLI prints it, exit 2."""


KIB = 1024
MIB = 1024 * KIB

_BOMS = (
    (b"\xff\xfe\x00\x00", "UTF-32"),
    (b"\x00\x00\xfe\xff", "UTF-32"),
    (b"\xff\xfe", "UTF-16"),
    (b"\xfe\xff", "UTF-16"),
)


def _size_text(size: int) -> str:
    if size >= MIB:
        return f"{size / MIB:.1f} MB"
    if size >= KIB:
        return f"{size / KIB:.0f} KB"
    return f"{size} bytes"


def file_kind(mode: int) -> str:
    """A file's kind in words ("a folder", "a FIFO (named pipe)", "a device", ...), for a message."""
    return _file_kind(mode)


def _file_kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def read_user_bytes(path: str | Path, *, what: str, max_bytes: int, error: ErrorFactory,
                    root: str | Path | None = None) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; anything else raises ``error(one line)``.

    The file's kind is checked before it is opened (opening a FIFO waits for a
    writer, a device may never end), and its size before it is read whole.
    With ``root`` (the data or run folder the file belongs to), a symbolic link
    anywhere below ``root`` is refused and never followed.
    """
    path = Path(path)
    nofollow = 0
    if root is not None:
        refuse_links(path, root=root, what=what, error=error)
        nofollow = os.O_NOFOLLOW
    try:
        info = os.lstat(path) if root is not None else os.stat(path)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from exc
    except ValueError as exc:  # an embedded NUL byte in the path
        raise error(f"cannot read {what} {path!r}: {exc}") from exc
    if not stat.S_ISREG(info.st_mode):
        raise error(f"cannot read {what} {path}: it is {_file_kind(info.st_mode)}, not a file")
    if info.st_size > max_bytes:
        raise error(f"{what} {path} is {_size_text(info.st_size)}, over the limit of {_size_text(max_bytes)}")
    try:
        # O_NONBLOCK: if a FIFO was swapped in after the stat, opening it does not wait for a writer.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | nofollow | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        if exc.errno == errno.ELOOP and nofollow:
            raise error(_link_message(what, path)) from exc
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from exc
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise error(f"cannot read {what} {path}: it is not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as handle:
            data = handle.read(max_bytes + 1)  # one byte more tells a file that grew past the limit
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from exc
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise error(f"{what} {path} is over the limit of {_size_text(max_bytes)}")
    return data


def decode_user_text(data: bytes, *, where: str, error: ErrorFactory) -> str:
    """UTF-8 text (a leading UTF-8 BOM is dropped); ``where`` starts the one-line message."""
    for bom, encoding in _BOMS:
        if data.startswith(bom):
            raise error(f"{where}: {encoding} text, not UTF-8 (save it as UTF-8)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{where}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})") from exc


def read_user_text(path: str | Path, *, what: str, max_bytes: int, error: ErrorFactory,
                   root: str | Path | None = None) -> str:
    """The UTF-8 text of a user's file (see ``read_user_bytes``); every problem is ``error(one line)``."""
    data = read_user_bytes(path, what=what, max_bytes=max_bytes, error=error, root=root)
    return decode_user_text(data, where=f"{what} {path}", error=error)


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def parse_user_json(text: str, *, where: str, error: ErrorFactory) -> Any:
    """Strict JSON (no NaN or Infinity) from a user's text; ``where`` starts the one-line message."""
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise error(f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from exc
    except RecursionError as exc:
        raise error(f"{where}: not valid JSON (nested too deeply)") from exc
    except ValueError as exc:  # NaN/Infinity, or an integer with more digits than Python converts
        problem = "a number has too many digits" if "digits" in str(exc) else str(exc)
        raise error(f"{where}: not valid JSON ({problem})") from exc


def read_user_json(path: str | Path, *, what: str, max_bytes: int, error: ErrorFactory,
                   root: str | Path | None = None) -> Any:
    """The parsed JSON of a user's file; not a file, too big, not UTF-8, not JSON, too deep: ``error``."""
    text = read_user_text(path, what=what, max_bytes=max_bytes, error=error, root=root)
    return parse_user_json(text, where=f"{what} {path}", error=error)


def read_user_toml(path: str | Path, *, what: str, max_bytes: int, error: ErrorFactory) -> dict[str, Any]:
    """The parsed TOML of a user's file; not a file, too big, not UTF-8, not TOML, too deep: ``error``."""
    text = read_user_text(path, what=what, max_bytes=max_bytes, error=error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {path}: not valid TOML ({exc})") from exc
    except RecursionError as exc:
        raise error(f"{what} {path}: not valid TOML (nested too deeply)") from exc


# ---------------------------------------------------------------- data of record: no link followed


def _link_message(what: str, link: Path) -> str:
    return (f"{link} is a symbolic link; {what} is never read or written through a link "
            "(replace the link with the real file or folder)")


def refuse_links(path: str | Path, *, root: str | Path, what: str, error: ErrorFactory) -> None:
    """``error(one line)`` if ``path`` is not below ``root`` or any of its components below ``root`` is a link.

    ``root`` itself is the folder the user named and may be reached through a
    link; what lies inside it is the tool's own. Components that do not exist
    yet are fine (they will be created by the tool, not through a link).
    """
    path, root = Path(path), Path(root)
    try:
        relative = path.relative_to(root)
    except ValueError:
        raise error(f"{what} {path} is not inside the folder {root}") from None
    probe = root
    for part in relative.parts:
        if part in ("..", "."):
            raise error(f"{what} {path} is not inside the folder {root}")
        probe = probe / part
        try:
            info = os.lstat(probe)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise error(f"cannot read {what} {probe}: {exc.strerror or exc}") from exc
        if stat.S_ISLNK(info.st_mode):
            raise error(_link_message(what, probe))


def open_in_folder(path: str | Path, flags: int, *, root: str | Path | None, what: str, error: ErrorFactory,
                   mode: int = 0o644) -> int:
    """``os.open`` of a file of a data or run folder: no link below ``root`` followed (``error`` names it);
    with no ``root``, the file itself still may not be a link.

    Other failures are the ``OSError`` of ``os.open``, for the caller to word.
    """
    path = Path(path)
    if root is not None:
        refuse_links(path, root=root, what=what, error=error)
    try:
        return os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # a link swapped in after the check
            raise error(_link_message(what, path)) from exc
        raise


# ---------------------------------------------------------------- outputs: a regular file, a folder, or nothing


def refuse_special_output(path: str | Path, *, option: str, error: ErrorFactory, folder: bool = False) -> None:
    """``error(one line)`` unless ``path`` is absent or a regular file (``folder``: a folder, or a file the
    caller refuses in its own words).

    A device (``/dev/full``, ``/dev/null``), a FIFO or a socket in an output's place is never replaced by a
    file (``os.replace`` would swap out the device node, as root) nor written into. A link is judged by what it
    points at; ``atomic_write_bytes`` refuses a link in a file's place on its own.
    """
    path = Path(path)
    try:
        info = os.stat(path)
    except (OSError, ValueError):  # absent, under a file, a NUL byte: the caller's own checks word it
        return
    if folder and (stat.S_ISDIR(info.st_mode) or stat.S_ISREG(info.st_mode)):
        return  # a file where a folder belongs: the caller's checks say so in their words
    if not folder and stat.S_ISREG(info.st_mode):
        return
    wanted = "a folder" if folder else "a regular file"
    raise error(f"{option} {path} is {_file_kind(info.st_mode)}, not {wanted}; choose a path that is absent or "
                f"{wanted}")


# ---------------------------------------------------------------- locks: an flock on a regular file


def open_lock_file(path: str | Path, *, root: str | Path | None, what: str, error: ErrorFactory,
                   create: bool = True) -> int:
    """A descriptor on a lock file, which must be a regular file: a FIFO, a device or a folder in its place is
    refused (``error``), never waited on or used as a lock; inside ``root`` no link is followed.

    Opened with ``O_NONBLOCK`` so a FIFO swapped in is not waited on either. Other open failures: ``error`` too.
    """
    path = Path(path)
    flags = (os.O_RDWR | os.O_CREAT) if create else os.O_RDONLY
    try:
        fd = open_in_folder(path, flags | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0), root=root, what=what,
                            error=error)
    except IsADirectoryError as exc:
        raise error(f"lock file {path} is a folder, not a file (remove it)") from exc
    except OSError as exc:
        raise error(f"cannot open lock file {path}: {exc.strerror or exc}") from exc
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise error(f"lock file {path} is {_file_kind(mode)}, not a file (remove it)")
    return fd


def try_flock(fd: int) -> bool:
    """Take the exclusive flock on ``fd`` without waiting; False if another open file holds it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def holder_record() -> bytes:
    """The line a lock's holder writes into its lock file: who (pid, host) and since when."""
    from datetime import datetime

    since = datetime.now().astimezone().isoformat(timespec="seconds")
    return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": since}).encode() + b"\n"


def _holder_text(fd: int) -> str:
    try:
        record = json.loads(os.pread(fd, 4096, 0).decode("utf-8"))
        return f" (pid {int(record['pid'])} on {record['host']}, since {record['since']})"
    except (OSError, ValueError, KeyError, TypeError):
        return ""


@contextmanager
def folder_lock(folder: str | Path, name: str, *, what: str, error: ErrorFactory) -> Iterator[None]:
    """Hold the exclusive flock on ``folder/name`` (a regular file, made if absent) for the ``with`` block.

    One writer at a time: a second process gets ``error`` at once, naming the holder (its pid, host and start,
    written into the file while held and emptied on release), never a wait. The flock goes with its process,
    however it ends. ``folder`` must exist; no link inside it is followed.
    """
    folder = Path(folder)
    path = folder / name
    fd = open_lock_file(path, root=folder, what="a lock file", error=error)
    key = _file_key(fd)
    if key in _HELD:  # this process holds it already (the CLI took it before starting workers): nested, not a rival
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
            os.close(fd)  # an flock belongs to the first descriptor's open file: closing this one keeps it
        return
    try:
        if not try_flock(fd):
            raise error(f"{what} {folder} is in use by another writer{_holder_text(fd)}; wait for it to end "
                        "(two writers would interleave their rows)")
        with suppress(OSError):  # who holds it is only for messages; the flock is what counts
            os.ftruncate(fd, 0)
            os.pwrite(fd, holder_record(), 0)
        _HELD[key] = 1
        try:
            yield
        finally:
            del _HELD[key]
            with suppress(OSError):
                os.ftruncate(fd, 0)
    finally:
        os.close(fd)


_HELD: dict[tuple[int, int], int] = {}  # (device, inode) of each lock file this process holds -> nesting depth


def _file_key(fd: int) -> tuple[int, int]:
    info = os.fstat(fd)
    return info.st_dev, info.st_ino


# ---------------------------------------------------------------- writing


def fsync_dir(path: str | Path) -> None:
    """Make a folder's entries (a file created, renamed or removed in it) durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes, *, root: str | Path | None = None,
                       what: str = "file", error: ErrorFactory = FileRefusedError) -> None:
    """Replace ``path`` with ``data`` so a crash leaves the old file or the new one, never a part.

    A temporary file in the same folder is written and fsynced, renamed over
    ``path``, then the folder is fsynced so the rename itself survives a crash.
    A link in ``path``'s place is refused (``error``), as is any link below
    ``root`` when it is given. A failed write (a full disk) removes the
    temporary file and raises the ``OSError`` with ``path`` as its file name.
    """
    path = Path(path)
    if root is not None:
        refuse_links(path, root=root, what=what, error=error)
    elif path.is_symlink():
        raise error(_link_message(what, path))
    try:
        info = os.lstat(path)
    except OSError:
        info = None
    if info is not None and not stat.S_ISREG(info.st_mode) and not stat.S_ISLNK(info.st_mode):
        # os.replace would swap a device node or a FIFO out for a regular file (as root, /dev/full included)
        raise error(f"cannot write {what} {path}: it is {_file_kind(info.st_mode)}, not a file")
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        # O_EXCL: never opens an existing file or a link; the umask applies, as for open().
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except OSError as exc:
        temporary.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def atomic_write_text(path: str | Path, text: str, *, root: str | Path | None = None, what: str = "file",
                      error: ErrorFactory = FileRefusedError) -> None:
    """``atomic_write_bytes`` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"), root=root, what=what, error=error)


@contextmanager
def staged_folder(target: str | Path, *, what: str, error: ErrorFactory) -> Iterator[Path]:
    """A fresh folder beside ``target`` (in its parent) to build an output in; on success it becomes ``target``.

    Written whole or not at all: if the ``with`` block fails, the staging folder is removed and ``target`` is as
    it was. On success an absent ``target`` is the staging folder renamed (one atomic rename); an existing one
    (a report folder written before) gets each new file by one rename, and keeps files it had that the new
    output does not make. No link inside ``target`` is followed (a ``figures/`` made a link to another place is
    refused before anything is built: the files would land there), and ``target`` itself must be a folder.
    """
    import shutil

    target = Path(target)
    refuse_special_output(target, option=what, error=error, folder=True)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise error(f"cannot make {what} {target}: {exc.strerror or exc}") from exc
    if target.is_dir():
        for path in sorted(Path(target).rglob("*")):
            if path.is_symlink():
                raise error(_link_message(what, path))
    staging = parent / f".{target.name}.{secrets.token_hex(4)}.tmp"
    try:
        staging.mkdir()
    except OSError as exc:
        raise error(f"cannot make {what} {target}: {exc.strerror or exc}") from exc
    try:
        yield staging
        if not os.path.lexists(target):
            os.rename(staging, target)
            fsync_dir(parent)
            return
        for path in sorted(staging.rglob("*")):
            destination = target / path.relative_to(staging)
            if path.is_dir():
                refuse_links(destination, root=target, what=what, error=error)
                destination.mkdir(exist_ok=True)
            else:
                refuse_links(destination, root=target, what=what, error=error)
                if os.path.lexists(destination) and not os.path.isfile(destination):
                    raise error(f"cannot write {destination}: it is {_file_kind(os.lstat(destination).st_mode)}")
                os.replace(path, destination)
        fsync_dir(target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def nan_to_none(value: Any) -> Any:
    """``value`` with every NaN or infinity, however deep in dicts, lists and tuples, replaced by None.

    For strict JSON (``json.dumps(..., allow_nan=False)``): a failed evaluation's
    fitness is NaN in memory and null on disk. Dict keys become strings, as JSON's are.
    """
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(key): nan_to_none(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [nan_to_none(item) for item in value]
    return value
