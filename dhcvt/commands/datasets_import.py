"""``dhcvt datasets import LOG.csv --map MAP.toml [--rig FILE.toml] --out DIR``: foreign log → dataset."""

from __future__ import annotations

import argparse

COMMAND = ("datasets", "import")
HELP = "import a foreign CSV log (e.g. a 20-sim 4C export) through a column map"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG.csv", help="the CSV log")
    parser.add_argument("--map", required=True, metavar="MAP.toml",
                        help="column map (see datasets/FORMAT.md; example in datasets/examples/)")
    parser.add_argument("--out", required=True, metavar="DIR", help="new dataset directory")
    parser.add_argument("--rig", metavar="FILE.toml",
                        help="partial rig file (inertias, ratio map, motor-to-sphere reduction, encoders) "
                        "recorded in the dataset as its rig parameters")


def run(args: argparse.Namespace) -> int:
    from dhcvt.datasets.log_import import import_log

    meta = import_log(args.log, args.map, args.out, rig=args.rig)
    print(f"{args.out}: imported {meta['n_rows']} rows ({meta['experiment']['name']}, {len(meta['columns'])} columns)")
    return 0
