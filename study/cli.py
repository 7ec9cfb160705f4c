"""study's subcommand: `export` (the captured-designs dataset for evolution).

`study` and `replay` (which run the Textual app) are tui/'s, in tui/cli.py.
"""

from __future__ import annotations

import argparse
import sys


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    export = subparsers.add_parser(
        "export", help="export the captured designs (per environment, duplicates counted once) for evolution"
    )
    export.add_argument("--data", default="study-data", help="study data folder (default: study-data)")
    export.add_argument("--out", required=True, help="output JSON file, e.g. designs.json")
    export.add_argument("--force", action="store_true",
                        help="write --out even inside a data or run folder, or over a file of saved data")
    export.set_defaults(handler=run_export)


def run_export(args: argparse.Namespace) -> int:
    from evorobogami.records import refuse_output_over_records
    from evorobogami.study.errors import StudyError
    from evorobogami.study.export import collect_dataset, format_summary, write_dataset

    refuse_output_over_records(args.out, force=args.force, error=StudyError)
    dataset, warnings = collect_dataset(args.data)
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)
    write_dataset(dataset, args.out)
    print(format_summary(dataset))
    print(f"wrote {args.out}")
    return 0
