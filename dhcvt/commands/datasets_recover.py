"""``dhcvt datasets recover DATASET``: close a dataset whose run was killed."""

from __future__ import annotations

import argparse

COMMAND = ("datasets", "recover")
HELP = "mark a dataset left 'running' by a killed run as 'aborted' and cut a partial last line"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="DATASET", help="dataset directory")
    parser.add_argument("--force", action="store_true",
                        help="recover even if the writing process still seems to run on this host")


def run(args: argparse.Namespace) -> int:
    from dhcvt.datasets.dataset import read_meta, recover_dataset

    before = read_meta(args.dataset)["status"]
    meta = recover_dataset(args.dataset, force=args.force)
    if before != "running":
        print(f"{args.dataset}: already closed (status {before!r}); nothing to do")
    else:
        print(f"{args.dataset}: marked 'aborted', {meta['n_rows']} rows kept ({meta['reason']})")
    return 0
