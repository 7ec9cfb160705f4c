"""Test helpers for real processes: a pty to run the app in, a process's descendants, waiting for them to end."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import pty
import signal
import socket
import struct
import subprocess
import termios
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
EVOROBOGAMI = ROOT / ".venv" / "bin" / "evorobogami"


class PtyProcess:
    """A command on the slave side of a pty sized ``columns`` x ``rows``; the master is read (and kept) by a thread.

    The reader matters: a process that writes to a pty nobody reads blocks once the buffer is full (sshd
    reads a session's pty in the same way).
    """

    def __init__(self, command: Sequence[str], *, env: dict[str, str] | None = None, columns: int = 80,
                 rows: int = 24) -> None:
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))
        self.process = subprocess.Popen(list(command), stdin=slave, stdout=slave, stderr=slave, env=env,
                                        start_new_session=True, cwd=ROOT)
        os.close(slave)
        self._output: list[bytes] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:  # EIO once every process on the slave side has gone
                return
            if not data:
                return
            self._output.append(data)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    @property
    def output(self) -> bytes:
        return b"".join(self._output)

    @property
    def text(self) -> str:
        """What it wrote so far, decoded (a character cut in two at the end shows as U+FFFD)."""
        return self.output.decode("utf-8", "replace")

    def wait(self, timeout_s: float) -> int:
        """Its exit status, once it has ended within ``timeout_s`` (and the reader has read what it left)."""
        try:
            return self.process.wait(timeout=timeout_s)
        finally:
            self._reader.join(timeout=2)

    def close(self) -> None:
        """Kill it and its session (it leads one of its own) if still running, and close the pty."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()
        self._reader.join(timeout=5)
        os.close(self.master)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (the kernel's pick, so parallel tests do not collide)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_until(condition: Callable[[], object], timeout_s: float, what: str | Callable[[], str], *,
               pause: Callable[[float], object] = time.sleep) -> None:
    """Wait for ``condition``; ``what`` (or what it returns, asked only on a time-out) names it in the error.

    ``pause(seconds)`` waits between two looks (Playwright's sync API delivers events only inside its own calls:
    pass ``lambda s: page.wait_for_timeout(s * 1000)``).
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        pause(0.05)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what() if callable(what) else what}")


def living(processes: Sequence[psutil.Process]) -> list[psutil.Process]:
    alive = []
    for process in processes:
        try:
            if process.status() != psutil.STATUS_ZOMBIE:
                alive.append(process)
        except psutil.NoSuchProcess:
            pass
    return alive


def describe(processes: Sequence[psutil.Process]) -> str:
    lines = []
    for process in processes:
        try:
            lines.append(f"{process.pid}: {' '.join(process.cmdline())[:160]}")
        except psutil.Error:
            lines.append(f"{process.pid}: (gone)")
    return "\n".join(lines)


def end_within(processes: Sequence[psutil.Process], timeout_s: float) -> list[psutil.Process]:
    """Wait up to ``timeout_s`` for ``processes`` to end (reaping those that are ours); the ones still alive."""
    deadline = time.monotonic() + timeout_s
    while True:
        psutil.wait_procs(processes, timeout=0.1)
        alive = living(processes)
        if not alive or time.monotonic() > deadline:
            return alive


def kill_all(processes: Sequence[psutil.Process]) -> None:
    for process in processes:
        with contextlib.suppress(psutil.NoSuchProcess):
            process.kill()
    psutil.wait_procs(processes, timeout=5)


# ---------------------------------------------------------------- what they wrote


def events(log: Path) -> list[dict]:
    """The capture log's events as a process under test left them (none if it wrote nothing yet)."""
    if not log.exists():
        return []
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


def kinds(log: Path) -> list[str]:
    return [event["event"] for event in events(log)]


class Tmux:
    """One tmux server of its own (-L), one window of ``columns`` x ``rows`` running ``command``."""

    def __init__(self, command: list[str], socket_name: str, *, columns: int = 100, rows: int = 30) -> None:
        self.base = ["tmux", "-L", socket_name, "-f", "/dev/null"]
        subprocess.run([*self.base, "new-session", "-d", "-s", "study", "-x", str(columns), "-y", str(rows),
                        "--", *command], check=True)
        subprocess.run([*self.base, "set-option", "-t", "study", "remain-on-exit", "on"], check=True)

    def screen(self) -> str:
        return subprocess.run([*self.base, "capture-pane", "-p", "-t", "study"], capture_output=True,
                              text=True).stdout

    def keys(self, *keys: str, literal: bool = False) -> None:
        subprocess.run([*self.base, "send-keys", "-t", "study", *(["-l"] if literal else []), *keys], check=True)

    def show(self, format_: str) -> str:
        """A tmux format for the pane, e.g. ``#{pane_title}``."""
        return subprocess.run([*self.base, "display-message", "-p", "-t", "study", format_],
                              capture_output=True, text=True).stdout.strip()

    def exited(self) -> bool:
        return self.show("#{pane_dead}") == "1"

    def close(self) -> None:
        """End the server, and wait for what ran in the pane (it saves and quits on the SIGHUP) to end."""
        try:
            pane = psutil.Process(int(self.show("#{pane_pid}")))
            processes = [pane, *pane.children(recursive=True)]
        except (ValueError, psutil.Error):
            processes = []
        subprocess.run([*self.base, "kill-server"], capture_output=True)
        kill_all(end_within(processes, 30))
