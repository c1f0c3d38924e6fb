"""``dhcvt fit friction``: friction from rig datasets, or IDIM-LS on any position/torque CSV.

Two modes (library: :mod:`ident.friction` and :mod:`ident.idim`)::

    dhcvt fit friction DATASET... --out FRICTION.json
    dhcvt fit friction --csv FILE --position-col Q --torque-col T [--time-col t_s]
                       [--asymmetric] [--stribeck] [--method ols|wls] [--offset VALUE]
                       [--validate-csv FILE2] --out F.json

Figures are saved next to the JSON (``--no-figures`` to skip them). Warnings of the fit (poor
excitation, output friction not identified) are printed as ``dhcvt: warning: ...`` lines.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any

COMMAND = ("fit", "friction")
HELP = "fit friction from spin-down/friction-sweep datasets, or inertia + friction (IDIM-LS) from a CSV log"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("datasets", nargs="*", metavar="DATASET",
                        help="spin-down and friction-sweep dataset directories")
    parser.add_argument("--out", required=True, metavar="F.json", help="output JSON document")
    parser.add_argument("--no-figures", action="store_true", help="do not save figures next to --out")
    csv = parser.add_argument_group("position/torque log (IDIM-LS, inverse-dynamics identification after Gautier & Janot)")
    csv.add_argument("--csv", metavar="FILE", help="CSV log with a time, a position and a torque/force column")
    csv.add_argument("--position-col", metavar="Q", help="position column (rad or m; counts with --counts-per-rev)")
    csv.add_argument("--torque-col", metavar="T", help="applied torque/force column (N·m or N)")
    csv.add_argument("--time-col", default="t_s", metavar="COL", help="time column in s (default: t_s)")
    csv.add_argument("--validate-csv", metavar="FILE2", help="second log for cross-validation (same columns)")
    csv.add_argument("--asymmetric", action="store_true", help="separate ± viscous and Coulomb values")
    csv.add_argument("--method", choices=("ols", "wls"), default=None,
                     help="ols: classical IDIM-LS (Butterworth low-pass, decimation, ordinary LS); "
                     "wls: then block-weighted LS (library default: wls)")
    csv.add_argument("--offset", type=float, default=None, metavar="VALUE",
                     help="fix the torque offset to VALUE (0 for a rotary axis without gravity) instead of "
                     "fitting it: a log that moves in one direction then gives Coulomb directly")
    csv.add_argument("--stribeck", action="store_true", help="add a Stribeck term")
    csv.add_argument("--axis", choices=("rotary", "linear"), default=None,
                     help="units of the output (library default: rotary)")
    csv.add_argument("--cutoff-hz", type=float, default=None, help="Butterworth cut-off (default: from the data)")
    csv.add_argument("--velocity-threshold", type=float, default=None,
                     help="|velocity| below which samples are left out (default: from the data)")
    csv.add_argument("--torque-delay-s", type=float, default=None,
                     help="the logged torque acts this long after its time stamp (dt/2 for a held command)")
    csv.add_argument("--counts-per-rev", type=float, default=None,
                     help="the position column holds encoder counts with this many per revolution")
    csv.add_argument("--counter-bits", type=int, default=None, help="counter width for unwrapping counts")
    ds = parser.add_argument_group("datasets (spin-downs, friction sweeps)")
    ds.add_argument("--rig", metavar="FILE.toml",
                    help="partial rig file (inertias, encoders); its keys win over the datasets'")
    ds.add_argument("--inertia", choices=("rig", "identified"), default=None,
                    help="inertia that scales the coast-down rates into torques: the rig file's/dataset's, or "
                    "identified from spin-ups with a logged drive torque (default: identified where the "
                    "datasets allow it, else the rig's)")
    ds.add_argument("--min-speed-rad-per-s", type=float, default=None,
                    help="lowest flywheel speed used in coast-down fits (library default 2 rad/s)")
    ds.add_argument("--reconfiguration-stribeck", action="store_true",
                    help="fit a Stribeck term to the reconfiguration sweeps (needs >= 5 velocities)")


def _read_log(path: str, time_col: str, position_col: str, torque_col: str, args: argparse.Namespace):
    import numpy as np
    import pandas as pd

    from dhcvt.ident.encoder import counts_to_angle_rad
    from dhcvt.ident.errors import DatasetError

    try:
        # leading comment lines (a 20-sim 4C export starts with one) are skipped
        with open(path, encoding="utf-8", errors="replace") as fh:
            skip = 0
            for line in fh:
                if not line.startswith("#"):
                    break
                skip += 1
        frame = pd.read_csv(path, skiprows=skip)
    except FileNotFoundError:
        raise DatasetError(f"{path}: file not found; expected a CSV log") from None
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise DatasetError(f"{path}: not a readable CSV ({exc})") from None
    out = []
    for flag, col in (("--time-col", time_col), ("--position-col", position_col), ("--torque-col", torque_col)):
        if col not in frame.columns:
            raise DatasetError(f"{path}: column {col!r} ({flag}) missing; expected one of {list(frame.columns)}")
        values = pd.to_numeric(frame[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            raise DatasetError(
                f"{path}: column {col!r} has a missing or non-numeric value at data row {int(np.argmax(bad)) + 1}"
            )
        out.append(values)
    t, q, tau = out
    if args.counts_per_rev is not None:
        q = counts_to_angle_rad(np.round(q).astype(np.int64), args.counts_per_rev, args.counter_bits)
    return t, q, tau


def _print_warnings(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        print(f"dhcvt: warning: {w.message}", file=sys.stderr)


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    tmp.replace(path)


def _run_csv(args: argparse.Namespace) -> int:
    from dhcvt.ident.errors import InvalidParameterError
    from dhcvt.ident.idim import InverseDynamicsIdentifier

    if not args.position_col or not args.torque_col:
        raise InvalidParameterError("--csv needs --position-col and --torque-col")
    t, q, tau = _read_log(args.csv, args.time_col, args.position_col, args.torque_col, args)
    options: dict[str, Any] = {"asymmetric": args.asymmetric, "stribeck": args.stribeck}
    for key in ("axis", "cutoff_hz", "velocity_threshold", "torque_delay_s", "method", "offset"):
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est = InverseDynamicsIdentifier(**options).fit(t, q, tau)
        if args.validate_csv:
            t2, q2, tau2 = _read_log(args.validate_csv, args.time_col, args.position_col, args.torque_col, args)
            est.validate(t2, q2, tau2)
    _print_warnings(caught)
    doc = est.result_.to_json_dict()
    doc["source"] = {
        "csv": str(args.csv),
        "time_col": args.time_col,
        "position_col": args.position_col,
        "torque_col": args.torque_col,
        "validate_csv": args.validate_csv,
    }
    doc["warnings"] = [str(w.message) for w in caught]
    out = Path(args.out)
    if not args.no_figures:
        from dhcvt.ident.friction_figures import save_idim_figures

        out.parent.mkdir(parents=True, exist_ok=True)
        doc["figures"] = save_idim_figures(est, t, q, tau, out)
    _write_json(out, doc)
    r = est.result_
    summary = ", ".join(f"{n} = {v:.6g}" for n, v in zip(r.parameter_names, r.values, strict=True))
    print(f"{summary}; relative error {r.relative_error:.4g}"
          + (f", validation {r.validation_relative_error:.4g}" if r.validation_relative_error is not None else ""))
    return 0


def _run_datasets(args: argparse.Namespace) -> int:
    from dhcvt.ident.friction import fit_friction_datasets

    options: dict[str, Any] = {"stribeck": args.reconfiguration_stribeck}
    if args.min_speed_rad_per_s is not None:
        options["min_speed_rad_per_s"] = args.min_speed_rad_per_s
    if args.inertia is not None:
        options["inertia"] = args.inertia
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result, _ = fit_friction_datasets(args.datasets, args.out, figures=not args.no_figures, rig=args.rig,
                                          **options)
    _print_warnings(caught)
    if result.inertia is not None:
        j = result.inertia
        load = "" if j.load_inertia_kg_m2 is None else f", load side {j.load_inertia_kg_m2:.5g} kg·m²"
        print(f"inertia from spin-ups: input {j.input_inertia_kg_m2:.5g} kg·m²{load}")
    used = result.inertia_used
    if used is not None:
        def kgm2(x: float | None) -> str:
            return "–" if x is None else f"{x:.5g} kg·m²"

        if used.input_inertia_kg_m2 is None:
            print(f"no inertia to scale the torques with: {used.reason}")
        else:
            print(f"torques scaled with the {used.source} inertia {kgm2(used.input_inertia_kg_m2)} "
                  f"(rig {kgm2(used.rig_input_inertia_kg_m2)}, identified "
                  f"{kgm2(used.identified_input_inertia_kg_m2)}): {used.reason}")
    rates = result.input_per_inertia
    if rates is not None:
        print(f"input per unit inertia (no inertia known): F_c/J {rates.coulomb_decel_rad_per_s2:.5g} rad/s², "
              f"F_v/J {rates.viscous_rate_per_s:.5g} 1/s over {rates.n_points} coast(s)")
    for c in result.coast_downs:
        if c.deceleration_rms_fraction is not None:
            print(f"coast {c.t_start_s:.2f}–{c.t_end_s:.2f} s ({c.measured}): deceleration torque residual RMS "
                  f"{100 * c.deceleration_rms_fraction:.3g} % of its mean")
    for name in ("input", "output", "reconfiguration"):
        est = getattr(result, name)
        if est is not None:
            lo, hi = est.coulomb_ci95
            print(f"{name}: coulomb {est.coulomb_torque_Nm:.5g} N·m [{lo:.5g}, {hi:.5g}], "
                  f"viscous {est.viscous_Nm_s_per_rad:.5g} N·m·s/rad ({est.shaft} shaft)")
    return 0


def run(args: argparse.Namespace) -> int:
    from dhcvt.ident.errors import InvalidParameterError

    if args.csv and args.datasets:
        raise InvalidParameterError("give either DATASET directories or --csv FILE, not both")
    if args.csv:
        return _run_csv(args)
    if not args.datasets:
        raise InvalidParameterError("nothing to fit: give DATASET directories or --csv FILE")
    return _run_datasets(args)
