"""``dhcvt apply``: run a compensator document's model, or its inverse, over a CSV column."""

from __future__ import annotations

import argparse

COMMAND = ("apply",)
HELP = "run the hysteresis model (or with --inverse its compensator) over a CSV column"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("compensator", metavar="COMP.json", help="compensator document")
    parser.add_argument("--csv", metavar="FILE", required=True, help="input table")
    parser.add_argument("--input-col", metavar="C", required=True, help="column to run through the model")
    parser.add_argument(
        "--inverse",
        action="store_true",
        help="column holds output targets; write the commands of the compensator (inverse model)",
    )
    parser.add_argument("--out", metavar="OUT.csv", required=True, help="table to write (input table plus result columns)")
    parser.add_argument(
        "--result-col",
        default=None,
        help="name of the result column (default: '<output name>_model', or '<input name>_command' with --inverse)",
    )


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    from dhcvt import hysteresis
    from dhcvt.commands.fit_hysteresis import read_columns

    doc = hysteresis.load_compensator(args.compensator)
    values = read_columns(args.csv, [args.input_col])[args.input_col]
    table = pd.read_csv(args.csv)
    if args.inverse:
        u0 = hysteresis.resting_input(doc.model, float(values[0]), doc.valid_input_range) if values.size else None
        comp = doc.compensator(initial_input=u0)
        commands, clamped = comp.apply(values, return_clamped=True)
        name = args.result_col or f"{doc.input_name}_command"
        table[name] = commands
        table[f"{name}_clamped"] = clamped.astype(int)
        print(f"{int(clamped.sum())} of {values.size} commands clamped to {list(doc.valid_input_range)} {doc.input_unit}")
    else:
        name = args.result_col or f"{doc.output_name}_model"
        table[name] = doc.predict(values)
    table.to_csv(args.out, index=False, float_format="%.17g")
    print(f"wrote {args.out}")
    return 0
