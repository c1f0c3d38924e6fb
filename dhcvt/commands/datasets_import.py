"""``dhcvt datasets import LOG --map MAP.toml [--rig FILE.toml] [--strict] --out DIR``: foreign log → dataset."""

from __future__ import annotations

import argparse

COMMAND = ("datasets", "import")
HELP = "import a foreign text log (a 20-sim 4C export, an instrument's headerless log) through a column map"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="the text log (CSV, whitespace-separated, headerless, ...)")
    parser.add_argument("--map", required=True, metavar="MAP.toml",
                        help="column map (see datasets/FORMAT.md; examples in datasets/examples/)")
    parser.add_argument("--out", required=True, metavar="DIR", help="new dataset directory")
    parser.add_argument("--rig", metavar="FILE.toml",
                        help="partial rig file (inertias, ratio map, motor-to-sphere reduction, encoders) "
                        "recorded in the dataset as its rig parameters")
    parser.add_argument("--strict", action="store_true",
                        help="refuse a log with malformed lines (default: skip them and list their line "
                        "numbers in meta.json key import.skipped_lines)")


def run(args: argparse.Namespace) -> int:
    from dhcvt.datasets.log_import import import_log

    meta = import_log(args.log, args.map, args.out, rig=args.rig, strict=args.strict)
    record = meta["import"]
    print(f"{args.out}: imported {meta['n_rows']} rows ({meta['experiment']['name']}, {len(meta['columns'])} columns)")
    skipped = record["skipped_lines"]
    if skipped["count"]:
        first = ", ".join(f"{x['line']} ({x['reason']})" for x in skipped["lines"][:3])
        print(f"  skipped {skipped['count']} malformed line(s): {first}{' …' if skipped['count'] > 3 else ''}")
    if record["dropped_rows"]["count"]:
        print(f"  dropped {record['dropped_rows']['count']} row(s) by the map's time-stamp rules")
    if record["time_gaps"]:
        print(f"  {len(record['time_gaps'])} time gap(s) split the log into {len(record['runs'])} runs (run_index): "
              + ", ".join(f"{g['gap_s']:.3g} s after t = {g['after_s']:.3f} s" for g in record["time_gaps"][:3]))
    return 0
