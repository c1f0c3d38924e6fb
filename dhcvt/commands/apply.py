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
        "--experiment-col", metavar="E", default=None,
        help="column naming the experiment of each row (rows of one experiment contiguous): each experiment starts "
        "from the document's initial state (the compensator: at rest) with no memory of the previous one",
    )
    parser.add_argument(
        "--result-col",
        default=None,
        help="name of the result column (default: '<output name>_model', or '<input name>_command' with --inverse)",
    )


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from dhcvt import hysteresis
    from dhcvt.commands.fit_hysteresis import read_columns, read_experiments
    from dhcvt.hysteresis.experiments import experiment_bounds

    doc = hysteresis.load_compensator(args.compensator)
    values = read_columns(args.csv, [args.input_col])[args.input_col]
    table = pd.read_csv(args.csv)
    starts: list[int] = []
    if args.experiment_col is not None:
        starts, _ = read_experiments(args.csv, args.experiment_col, values.size)
    if args.inverse:
        commands = np.zeros(values.size)
        clamped = np.zeros(values.size, dtype=bool)
        for a, e in experiment_bounds(values.size, starts):
            u0 = hysteresis.resting_input(doc.model, float(values[a]), doc.valid_input_range)
            commands[a:e], clamped[a:e] = doc.compensator(initial_input=u0).apply(values[a:e], return_clamped=True)
        name = args.result_col or f"{doc.input_name}_command"
        table[name] = commands
        table[f"{name}_clamped"] = clamped.astype(int)
        print(f"{int(clamped.sum())} of {values.size} commands clamped to {list(doc.valid_input_range)} {doc.input_unit}")
    else:
        name = args.result_col or f"{doc.output_name}_model"
        table[name] = doc.predict(values, record_starts=starts)
    table.to_csv(args.out, index=False, float_format="%.17g")
    print(f"wrote {args.out}")
    return 0
