"""``dhcvt datasets ls DIR``: list the datasets in a directory."""

from __future__ import annotations

import argparse
from pathlib import Path

COMMAND = ("datasets", "ls")
HELP = "list the datasets under a directory (status, experiment, rows, run time)"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR", help="directory holding dataset directories")
    parser.add_argument("--verify", action="store_true",
                        help="read every dataset fully (columns, time, checksum), not only meta.json")


def _candidates(root: Path) -> list[Path]:
    from dhcvt.datasets.dataset import META_FILE

    if (root / META_FILE).exists():
        return [root]
    return sorted(p.parent for p in root.glob(f"**/{META_FILE}"))


def run(args: argparse.Namespace) -> int:
    from dhcvt.datasets.dataset import DatasetError, read_dataset, read_meta

    root = Path(args.directory)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a directory")
    rows = []
    for path in _candidates(root):
        name = str(path.relative_to(root)) if path != root else str(path)
        try:
            meta = read_meta(path)
            if args.verify:
                read_dataset(path)
        except DatasetError as exc:
            rows.append((name, "invalid", "", "", "", str(exc).split(": ", 1)[-1][:60]))
            continue
        n_rows = meta.get("n_rows")
        period = meta.get("control_period_s")
        run_s = f"{(n_rows - 1) * period:.1f}" if n_rows and period else ""
        rows.append((name, meta["status"], meta["experiment"]["name"],
                     "" if n_rows is None else str(n_rows), run_s, meta["rig"]["backend"]))
    if not rows:
        print(f"{root}: no datasets")
        return 0
    header = ("DATASET", "STATUS", "EXPERIMENT", "ROWS", "RUN_S", "BACKEND/NOTE")
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]
    for r in (header, *rows):
        print("  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip())
    return 0
