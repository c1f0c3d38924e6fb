"""``dhcvt fit hysteresis``: fit a PI hysteresis model and write the compensator document.

Two modes:

* ``--csv FILE --input-col U --output-col Y --out COMP.json``: any table with an input and an
  output column; with ``--experiment-col E``, the rows of each value of E are one experiment
  (contiguous rows), run from its own initial state (``--initial-state``) with no memory
  passed from one experiment to the next;
* ``DATASET... --out COMP.json``: rig datasets (motor angle ↦ sphere angle), handed to
  :func:`ident.hysteresis_fit.fit_hysteresis_datasets` with ``model``, and when given
  ``n_operators`` (as a one-element list), ``check``, ``holdout``, ``rig`` and
  ``initial_state``; each dataset is an experiment.

The model is chosen by cross-validation (:func:`hysteresis.select_model`): each experiment held
out in turn when there are two or more, else blocks of the record between reversals (each
branch, the minor loops' deciding, for a record with minor loops inside its major loop; blocks of
steps for a short staircase); ``--holdout-fraction`` holds out the tail only instead.
"""

from __future__ import annotations

import argparse
import hashlib
import os

COMMAND = ("fit", "hysteresis")
HELP = "fit a hysteresis model (PI, modified/generalized PI, KP Preisach; CSV table or rig datasets) and write COMP.json"

_MODELS = ("auto", "pi", "modified-pi", "generalized-pi", "preisach")

_KNOWN_UNITS = ("rad", "deg", "m", "mm", "um", "N", "Nm", "V", "A", "s", "rad_per_s")


def register(parser: argparse.ArgumentParser) -> None:
    from dhcvt.hysteresis.experiments import START_STATES

    parser.add_argument("datasets", nargs="*", metavar="DATASET", help="rig dataset directories")
    parser.add_argument("--csv", metavar="FILE", help="any table with an input and an output column")
    parser.add_argument("--input-col", metavar="U", help="input column of --csv (e.g. motor_angle_rad)")
    parser.add_argument("--output-col", metavar="Y", help="output column of --csv (e.g. sphere_angle_rad)")
    parser.add_argument("--out", metavar="COMP.json", required=True, help="compensator document to write")
    parser.add_argument(
        "--model",
        choices=_MODELS,
        default="auto",
        help="model family; 'auto' picks family and size on held-out RMS and max error (default: auto)",
    )
    parser.add_argument(
        "--n-operators", type=int, default=None,
        help="number of operators (for preisach: cells per axis of the Preisach grid; default: the model's own)",
    )
    parser.add_argument(
        "--max-threshold", type=float, default=None, help="largest play/stop threshold, input units (default: the model's own)"
    )
    parser.add_argument(
        "--holdout-fraction", type=float, default=None,
        help="hold out this tail fraction of a single record instead of cross-validating over blocks of it "
        "(--csv without --experiment-col, or a single DATASET)"
    )
    parser.add_argument(
        "--experiment-col", metavar="E", default=None,
        help="--csv: column naming the experiment of each row (rows of one experiment contiguous); each experiment "
        "starts from its own initial state, and the model choice leaves one experiment out at a time",
    )
    parser.add_argument(
        "--initial-state", choices=START_STATES, default="virgin",
        help="state every experiment starts from: 'virgin' (at rest at its first input, no memory) or 'settled' "
        "(after a first cycle over the experiment's input range: up to its maximum, down to its minimum, back to "
        "its first input); the document records it and 'dhcvt apply' uses it (default: virgin)",
    )
    parser.add_argument(
        "--per-fold", action="store_true",
        help="list the errors on each held-out experiment or block under each candidate",
    )
    parser.add_argument(
        "--check",
        choices=("raise", "warn", "ignore"),
        default=None,
        help="what to do with data a rate-independent monotone model cannot represent "
        "(default: the library's: raise for --csv, warn for datasets)",
    )
    parser.add_argument(
        "--holdout", metavar="DATASET", default=None, help="datasets mode: the dataset held out for model choice (default: the last)"
    )
    parser.add_argument("--rig", metavar="FILE.toml",
                        help="datasets mode: partial rig file (ratio map, encoders); its keys win over the datasets'")
    parser.add_argument("--input-unit", default=None, help="unit of the input (default: from the column name suffix)")
    parser.add_argument("--output-unit", default=None, help="unit of the output (default: from the column name suffix)")


def _unit_of(column: str) -> str:
    for unit in sorted(_KNOWN_UNITS, key=len, reverse=True):
        if column.endswith("_" + unit):
            return unit
    return "1"


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_columns(path: str, columns: list[str]) -> dict:
    """Read named float columns of a CSV file, with errors that name the file and column."""
    import numpy as np
    import pandas as pd

    try:
        table = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read as CSV ({exc})") from exc
    out = {}
    for col in columns:
        if col not in table.columns:
            raise ValueError(f"{path}: column {col!r} missing; expected one of {list(table.columns)}")
        try:
            values = table[col].to_numpy(dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: column {col!r} is not numeric ({exc})") from exc
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise ValueError(f"{path}: column {col!r} has {bad.size} non-finite values (first at row {int(bad[0])})")
        out[col] = values
    return out


def read_experiments(path: str, column: str, n_rows: int) -> tuple[list[int], list[str]]:
    """Start rows of experiments 2, 3, ... and every experiment's name, from a label column of
    a CSV file (rows of one experiment contiguous), with errors that name the file and column."""
    import pandas as pd

    from dhcvt.hysteresis.experiments import experiment_starts

    table = pd.read_csv(path)
    if column not in table.columns:
        raise ValueError(f"{path}: experiment column {column!r} missing; expected one of {list(table.columns)}")
    labels = table[column]
    if len(labels) != n_rows:
        raise ValueError(f"{path}: column {column!r} has {len(labels)} rows, expected {n_rows}")
    missing = labels.isna().to_numpy().nonzero()[0]
    if missing.size:
        raise ValueError(f"{path}: column {column!r} has {missing.size} empty labels (first at row {int(missing[0])})")
    text = labels.astype(str).to_numpy()
    try:
        starts = experiment_starts(text, where=f"{path}: column {column!r}")
    except Exception as exc:
        raise ValueError(str(exc)) from exc
    names = [f"{column} = {text[i]}" for i in [0, *starts]]
    return starts, names


def _estimator_options(args: argparse.Namespace) -> dict:
    opts: dict = {} if args.check is None else {"check": args.check}
    if args.n_operators is not None:
        opts["n_levels" if args.model == "preisach" else "n_operators"] = args.n_operators
    if args.max_threshold is not None:
        if args.model in ("preisach", "generalized-pi"):
            raise ValueError(f"--max-threshold applies to --model pi or modified-pi, not {args.model}")
        opts["max_threshold"] = args.max_threshold
    return opts


def print_selection(selection, per_fold: bool = False) -> None:
    """The candidates' cross-validated RMS and max errors, chosen one marked."""
    scheme = getattr(selection, "scheme", "")
    print("held-out errors of the candidates (* chosen)" + (f", {scheme}:" if scheme else ":"))
    print(selection.table(per_fold=per_fold))


def run(args: argparse.Namespace) -> int:
    if args.csv and args.datasets:
        raise ValueError("give either DATASET paths or --csv FILE, not both")
    if not args.csv and not args.datasets:
        raise ValueError("nothing to fit: give DATASET paths or --csv FILE --input-col U --output-col Y")
    if args.datasets:
        try:
            from dhcvt.ident.hysteresis_fit import fit_hysteresis_datasets
        except ImportError as exc:
            raise RuntimeError(
                f"fitting rig datasets needs ident.hysteresis_fit.fit_hysteresis_datasets, which is not available ({exc}); "
                "use --csv FILE --input-col U --output-col Y for a plain table"
            ) from exc
        kwargs: dict = {"model": args.model}
        if args.n_operators is not None:
            kwargs["n_operators"] = [args.n_operators]
        if args.check is not None:
            kwargs["check"] = args.check
        if args.holdout is not None:
            kwargs["holdout"] = args.holdout
        if args.rig is not None:
            kwargs["rig"] = args.rig
        if args.holdout_fraction is not None:
            kwargs["holdout_fraction"] = args.holdout_fraction
        if args.experiment_col is not None:
            raise ValueError("--experiment-col applies to --csv; each DATASET is an experiment already")
        if args.initial_state != "virgin":
            kwargs["initial_state"] = args.initial_state
        result = fit_hysteresis_datasets(list(args.datasets), args.out, **kwargs)
        selection = getattr(result, "selection", None)
        if selection is not None and hasattr(selection, "table"):
            print_selection(selection, args.per_fold)
        reason = getattr(selection, "reason", None)
        if reason:
            print(f"model: {reason}")
        print(f"wrote {args.out}")
        return 0
    if not args.input_col or not args.output_col:
        raise ValueError("--csv needs --input-col U and --output-col Y")

    from dhcvt import hysteresis
    cols = read_columns(args.csv, [args.input_col, args.output_col])
    u, y = cols[args.input_col], cols[args.output_col]
    starts: list[int] = []
    names = None
    if args.experiment_col is not None:
        starts, names = read_experiments(args.csv, args.experiment_col, u.size)
        if starts and args.holdout_fraction is not None:
            raise ValueError("--holdout-fraction applies to a single record; with --experiment-col each experiment is held out in turn")
    opts = _estimator_options(args)
    reason = None
    selection = None
    if args.model == "auto":
        cands = None
        fixed = {k: v for k, v in opts.items() if k != "check"}
        if fixed:
            cands = [hysteresis.Candidate("pi", tuple(fixed.items())), hysteresis.Candidate("modified-pi", tuple(fixed.items()))]
            if "n_operators" in fixed:
                cands.append(hysteresis.Candidate("generalized-pi", (("n_operators", fixed["n_operators"]),)))
                cands.append(hysteresis.Candidate("preisach", (("n_levels", fixed["n_operators"]),)))
        check = {} if args.check is None else {"check": args.check}
        if args.holdout_fraction is not None:
            check["holdout_fraction"] = args.holdout_fraction
        selection = hysteresis.select_model(u, y, candidates=cands, record_starts=starts, start_state=args.initial_state,
                                            experiment_names=names, **check)
        model = selection.model
        reason = selection.reason
        print_selection(selection, args.per_fold)
    else:
        classes = {
            "pi": hysteresis.PrandtlIshlinskii,
            "modified-pi": hysteresis.ModifiedPrandtlIshlinskii,
            "generalized-pi": hysteresis.GeneralizedPrandtlIshlinskii,
            "preisach": hysteresis.KrasnoselskiiPokrovskii,
        }
        model = classes[args.model](**opts).fit(u, y, record_starts=starts, start_state=args.initial_state)
    provenance = {
        "sources": [{"path": os.path.abspath(args.csv), "sha256": _sha256(args.csv)}],
        "columns": {"input": args.input_col, "output": args.output_col},
        "n_samples": int(u.size),
        "model_choice": reason or f"--model {args.model}",
        "initial_state": args.initial_state,
    }
    if args.experiment_col is not None:
        provenance["columns"]["experiment"] = args.experiment_col
        provenance["experiments"] = [{"name": n, "first_row": int(a)} for n, a in zip(names or [], [0, *starts], strict=True)]
    if selection is not None:
        provenance["selection"] = selection.to_dict()
    doc = hysteresis.save_compensator(
        args.out,
        model,
        input_name=args.input_col,
        input_unit=args.input_unit or _unit_of(args.input_col),
        output_name=args.output_col,
        output_unit=args.output_unit or _unit_of(args.output_col),
        provenance=provenance,
        initial_state=args.initial_state,
    )
    m = doc.fit_metrics
    print(f"model: {doc.model.model_type}" + (f" ({reason})" if reason else ""))
    if m is not None:
        print(
            f"fit: RMSE {m.rmse:.6g} {doc.output_unit} ({m.rmse_percent_of_span:.3g}% of span), "
            f"max error {m.max_abs_error:.6g} ({m.max_abs_error_percent_of_span:.3g}%), fit {m.fit_percent:.4g}%"
        )
    print(f"wrote {args.out}")
    return 0
