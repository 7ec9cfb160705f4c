"""The study app's start: seconds from the command to its first screen, and to the first words on the terminal.

`python bench/bench_startup.py [--before SRC] [--runs N]`: runs `evorobogami study` (no participant: the ID
screen comes first, as at a login) in a pseudo-terminal of 80x24, as an SSH login runs it, and reads what it
writes until the ID screen's words ("participant ID you were given") are on it; then it is sent ctrl+q and
waited for. Printed per run and as the median: the time to the first bytes of text a participant can read
("Starting..." where the app says it) and the time to the first screen. With ``--before SRC`` (a source tree of
this repository, e.g. `git archive <commit> | tar -x -C SRC`) the same is run from that tree too, the two
alternating run by run in one process, so that a busy machine slows both alike: compare them as a ratio.

A run from SRC imports the package from SRC/pkg/evorobogami, a folder of links the script makes (the package is
laid out as evorobogami.<folder>, see pyproject.toml's package-dir).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pty
import select
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIRST_SCREEN_TEXT = b"participant ID you were given"
# What a participant can read before the first screen: the app's own "Starting..." line, or any text at all.
STARTING_TEXT = b"Starting the EvoRobogami study"
TIMEOUT_S = 120.0
FOLDERS = ("sim", "render", "study", "tui", "evolution", "data")


def package_root(src: Path) -> Path:
    """A folder to put on PYTHONPATH that imports ``evorobogami`` (and its sub-packages) from ``src``."""
    pkg = src / "pkg"
    package = pkg / "evorobogami"
    if not package.exists():
        package.mkdir(parents=True)
        for module in (src / "evorobogami").glob("*.py"):
            (package / module.name).symlink_to(module)
        for folder in FOLDERS:
            (package / folder).symlink_to(src / folder)
    return pkg


def one_run(env: dict[str, str], data_dir: str) -> tuple[float, float]:
    """(seconds to the first readable text, seconds to the ID screen) of one start in an 80x24 pty."""
    command = [sys.executable, "-m", "evorobogami.cli", "study", "--data", data_dir]
    pid, fd = pty.fork()
    if pid == 0:  # the child: the app, on the pty as its terminal
        # Out of the repository: `python -m` puts the working folder first on the path, and this one's evorobogami/
        # would take the place of the tree asked for.
        os.chdir(data_dir)
        os.execvpe(command[0], command, env)
    import fcntl
    import struct
    import termios

    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    started = time.perf_counter()
    seen = b""
    first_text = first_screen = None
    while first_screen is None and time.perf_counter() - started < TIMEOUT_S:
        ready, _, _ = select.select([fd], [], [], 0.5)
        if not ready:
            continue
        try:
            chunk = os.read(fd, 65536)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
        now = time.perf_counter() - started
        if b"\x1b[6n" in chunk or b"\x1b[c" in chunk or b"\x1b[14t" in chunk:  # terminal queries: answer as xterm
            os.write(fd, b"\x1b[24;80R\x1b[?62;22c\x1b[4;480;800t")
        if first_text is None and (STARTING_TEXT in seen or FIRST_SCREEN_TEXT in seen):
            first_text = now
        if FIRST_SCREEN_TEXT in seen:
            first_screen = now
    os.write(fd, b"\x11")  # ctrl+q
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        select.select([fd], [], [], 0.2)
        with contextlib.suppress(OSError):
            os.read(fd, 65536)
    else:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
    os.close(fd)
    if first_screen is None:
        raise SystemExit(f"no first screen in {TIMEOUT_S:.0f} s; the app wrote: {seen[-400:]!r}")
    return float(first_text if first_text is not None else first_screen), float(first_screen)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", type=Path, help="a source tree to run too, alternating with this one")
    parser.add_argument("--runs", type=int, default=5, help="starts of each (default 5)")
    args = parser.parse_args()
    base = dict(os.environ, TERM="xterm-256color", COLORTERM="truecolor", PYOPENGL_PLATFORM="osmesa")
    base.pop("TEXTUAL_DRIVER", None)
    trees = {"now": dict(base)}
    if args.before is not None:
        trees = {"before": dict(base, PYTHONPATH=str(package_root(args.before.resolve()))), **trees}
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as data_dir:
        one_run(trees["now"], data_dir)  # a first start to fill the page cache and the bytecode caches
        for run in range(args.runs):
            for name, env in trees.items():
                text_s, screen_s = one_run(env, data_dir)
                times[name].append((text_s, screen_s))
                print(f"run {run + 1} {name:6s}: first text {text_s:5.2f} s, first screen {screen_s:5.2f} s",
                      flush=True)
    print(f"{'':13s}{'first text (median)':>22s}{'first screen (median)':>24s}")
    for name, pairs in times.items():
        text_s, screen_s = statistics.median(p[0] for p in pairs), statistics.median(p[1] for p in pairs)
        print(f"{name:13s}{text_s:20.2f} s{screen_s:22.2f} s")
    if "before" in times:
        ratio = statistics.median(p[1] for p in times["now"]) / statistics.median(p[1] for p in times["before"])
        print(f"first screen, now / before: {ratio:.2f}x")
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    print(f"host: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}; python {sys.version.split()[0]}; "
          f"git {commit.stdout.strip()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
