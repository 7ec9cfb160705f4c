"""`evorobogami SUBCOMMAND ...`: parses, hands over to the package that owns the subcommand, prints.

Each package's ``cli`` module has ``register(subparsers)``, which adds its
subcommands with ``set_defaults(handler=...)``; a handler takes the parsed
arguments and returns the exit status. Handlers import their heavy
dependencies themselves, so ``--help`` stays fast. A user error (an
``EvorobogamiError``: every package's error family derives from it) is
printed as one line and exits 2; so is an
operating system error nobody anticipated (a full disk, a read-only folder),
with the file it concerns: it too is for the user to fix.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from evorobogami import __version__
from evorobogami.errors import EvorobogamiError

# The order here is the order in `evorobogami --help`.
COMMAND_MODULES = (
    "evorobogami.tui.cli",
    "evorobogami.study.cli",
    "evorobogami.study.links_cli",
    "evorobogami.sim.cli",
    "evorobogami.render.cli",
    "evorobogami.evolution.cli",
)
class OneLineParser(argparse.ArgumentParser):
    """An argument error is one line naming the problem (argparse's usage block is left to --help)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="evorobogami",
        description="Human-in-the-loop evolutionary robotics (EvoRobogami, GECCO 2022).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def _describe_os_error(exc: OSError) -> str:
    return f"{exc.filename}: {exc.strerror or exc}" if exc.filename else str(exc.strerror or exc)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except EvorobogamiError as exc:
        print(f"evorobogami {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the machine's state (disk full, a folder made read-only mid-run): the user can fix it
        print(f"evorobogami {args.command}: error: {_describe_os_error(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"evorobogami {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
