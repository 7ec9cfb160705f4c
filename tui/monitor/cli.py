"""`evorobogami monitor --data DIR [--once [--json]]`: the live study monitor, or one snapshot of it."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from evorobogami.study.monitor import ParticipantStatus

# Below a tenth of a second the table redraws faster than anyone reads it and polling starves the keys (q).
MIN_INTERVAL_S = 0.1
MAX_INTERVAL_S = 3600.0


def register(subparsers: argparse._SubParsersAction) -> None:
    monitor = subparsers.add_parser(
        "monitor",
        help="watch a running study: each participant's stage, budget, fitness, connection and warnings (read-only)",
        description="A live, read-only table of a study's participants, refreshed once a second. It takes no "
        "lock and writes nothing, so it can run beside the participants' sessions. Keys: q quit, r refresh.",
    )
    monitor.add_argument("--data", metavar="DIR", required=True, help="the study's data folder")
    monitor.add_argument("--once", action="store_true", help="print one snapshot as a text table and exit")
    monitor.add_argument("--json", action="store_true", help="print one snapshot as JSON and exit (implies --once)")
    monitor.add_argument("--interval", type=float, default=1.0, metavar="S",
                         help=f"seconds between refreshes, {MIN_INTERVAL_S:g}-{MAX_INTERVAL_S:g} (default: 1)")
    monitor.set_defaults(handler=run_monitor)


def run_monitor(args: argparse.Namespace) -> int:
    from evorobogami.study.errors import StudyError
    from evorobogami.study.monitor import StudyMonitor, disk_warning

    if not MIN_INTERVAL_S <= args.interval <= MAX_INTERVAL_S:
        raise StudyError(f"--interval must be in [{MIN_INTERVAL_S:g}, {MAX_INTERVAL_S:g}] seconds, "
                         f"got {args.interval:g}")
    if args.once or args.json:
        monitor = StudyMonitor(args.data)
        statuses = monitor.poll()
        disk = disk_warning(monitor.free_bytes, monitor.data_dir)
        if args.json:
            print(json.dumps({"data": str(args.data), "participants": [s.to_json() for s in statuses],
                              "errors_without_participant": monitor.unattributed_errors,
                              "free_bytes": monitor.free_bytes, "disk_warning": disk}, indent=1))
        else:
            print(snapshot_table(statuses) + (f"\nwarning: {disk}" if disk else ""))
        return 0
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise StudyError("the monitor needs a terminal; use --once or --json for a snapshot")
    from evorobogami.tui.monitor.app import MonitorApp

    MonitorApp(args.data, interval_s=args.interval).run()
    return 0


def snapshot_table(statuses: list[ParticipantStatus]) -> str:
    """The monitor's table as plain text (the same cells as the app), then each participant's warnings."""
    from evorobogami.tui.monitor.app import COLUMNS, row_cells

    rows = [[label for _key, label in COLUMNS]]
    rows += [[str(cell) for cell in row_cells(status).values()] for status in statuses]
    widths = [max(len(row[k]) for row in rows) for k in range(len(COLUMNS))]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip() for row in rows]
    for status in statuses:
        lines += [f"{status.participant}: {warning}" for warning in status.warnings]
    return "\n".join(lines)
