"""``dhcvt export COMP.json --c DIR``: C source of the compensator (header + .c file)."""

from __future__ import annotations

import argparse

COMMAND = ("export",)
HELP = "export a compensator document as C source (no dynamic allocation)"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("compensator", metavar="COMP.json", help="compensator document")
    parser.add_argument("--c", metavar="DIR", dest="c_dir", required=True, help="directory for <prefix>.h and <prefix>.c")
    parser.add_argument("--prefix", default="dhcvt_comp", help="C symbol and file prefix (default: dhcvt_comp)")


def run(args: argparse.Namespace) -> int:
    from dhcvt import hysteresis
    doc = hysteresis.load_compensator(args.compensator)
    paths = hysteresis.write_c(
        args.c_dir, doc.inverse, prefix=args.prefix, input_name=doc.input_name, output_name=doc.output_name
    )
    for path in paths:
        print(f"wrote {path}")
    return 0
