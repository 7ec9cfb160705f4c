"""`evorobogami links`: one signed study link per participant, for the experimenter to send out."""

from __future__ import annotations

import argparse
from pathlib import Path

MAX_LINKS = 100_000


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    links = subparsers.add_parser(
        "links",
        help="make one signed study link per participant for `evorobogami serve` (participant_id_from = "
        "\"signed_link\")",
        description="Print one signed link per participant as CSV (participant,link). A link opens only its own "
        "participant; it cannot be guessed or changed without the link secret, which is made in the data folder "
        "(link-secret) the first time. Give the IDs, or --count with --prefix.",
    )
    links.add_argument("participants", nargs="*", metavar="ID", help="participant IDs")
    links.add_argument("--url", required=True, help="the address participants open (the server's --public-url)")
    links.add_argument("--count", type=int, metavar="N", help="make N IDs: PREFIX001, PREFIX002, ...")
    links.add_argument("--prefix", default="P", help="prefix of the IDs --count makes (default: P)")
    links.add_argument("--start", type=int, default=1, metavar="K", help="first number --count uses (default: 1)")
    links.add_argument("--config", metavar="FILE", help="study config TOML (default: the embedded data/study.toml)")
    links.add_argument("--data", metavar="DIR", help="data folder (default: the config's data_dir)")
    links.set_defaults(handler=run_links)


def run_links(args: argparse.Namespace) -> int:
    import csv
    import sys

    from evorobogami.study.config import load_config
    from evorobogami.study.errors import StudyError
    from evorobogami.study.online import link_secret, participant_link
    from evorobogami.study.participant import validate_participant_id

    config = load_config(args.config, overrides={"data_dir": Path(args.data)} if args.data else None)
    if config.participant_id_from != "signed_link":
        raise StudyError(f"the study config's participant_id_from is \"{config.participant_id_from}\": set it to "
                         "\"signed_link\" for the server to take IDs from these links")
    ids = list(args.participants)
    if args.count is not None:
        if not 1 <= args.count <= MAX_LINKS or args.start < 0:
            raise StudyError(f"--count must be in [1, {MAX_LINKS}] and --start at least 0")
        width = max(3, len(str(args.start + args.count - 1)))
        ids += [f"{args.prefix}{number:0{width}d}" for number in range(args.start, args.start + args.count)]
    if not ids:
        raise StudyError("give participant IDs, or --count N")
    for participant_id in ids:
        validate_participant_id(participant_id)
    if len(set(ids)) != len(ids):
        raise StudyError("a participant ID is given twice")
    secret = link_secret(config.data_dir)
    writer = csv.writer(sys.stdout, lineterminator="\n")
    writer.writerow(["participant", "link"])
    for participant_id in ids:
        writer.writerow([participant_id, participant_link(args.url, participant_id, secret)])
    return 0
