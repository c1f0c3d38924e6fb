"""``dhcvt calibrate``: a rig file from identified friction and inertias and grey-box fitted loops."""

from __future__ import annotations

import argparse
from pathlib import Path

COMMAND = ("calibrate",)
HELP = ("write a simulator rig file calibrated from data: friction and inertias from the fits, the "
        "hysteresis mechanism fitted so the simulated loops match the measured ones (report §6.2 rec. 4)")


def register(parser: argparse.ArgumentParser) -> None:
    from dhcvt.validation.calibration import CALIBRATED_KEYS_DEFAULT

    parser.add_argument("--rig", required=True, metavar="BASE.toml",
                        help="base rig file (start values; as-built or as-simulated by name)")
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="FRICTION.json [COMP.json] [DATASET ...]: the friction document (dhcvt fit friction), optionally the compensator "
                             "(dhcvt fit hysteresis; its sweep/minor-loop sources are the default datasets) "
                             "and sweep/minor-loops dataset directories whose loops the simulator must match")
    parser.add_argument("--out", required=True, metavar="RIG.toml",
                        help="calibrated rig file (every value commented with its source; residuals in the "
                             "header; details in RIG.calibration.json)")
    parser.add_argument("--fit-key", action="append", metavar="KEY",
                        help="dotted rig key fitted to the loops (repeatable; default: "
                             + ", ".join(CALIBRATED_KEYS_DEFAULT) + "); 'none' fits nothing")
    parser.add_argument("--max-evaluations", type=int, default=15,
                        help="largest number of least-squares evaluations (each replays every dataset; default 15)")
    parser.add_argument("--seed", type=int, default=None,
                        help="simulator noise seed of the replays (default: each dataset's own)")
    parser.add_argument("--quiet", action="store_true", help="no line per evaluation")
    parser.add_argument("--force", action="store_true",
                        help="start even when the scratch file system has less free space than a replay may need")


def run(args: argparse.Namespace) -> int:
    from dhcvt.acquisition.errors import InvalidParameterError
    from dhcvt.validation.calibration import (
        CALIBRATED_KEYS_DEFAULT,
        calibrate_rig,
        write_calibration,
    )

    friction, *rest = args.inputs
    compensator = None
    datasets = []
    for item in rest:
        path = Path(item)
        if path.is_file() and path.suffix == ".json":
            if compensator is not None:
                raise InvalidParameterError(f"{item}: a second JSON document; expected one compensator at most")
            compensator = item
        elif path.is_dir():
            datasets.append(item)
        else:
            raise InvalidParameterError(f"{item}: expected a compensator .json file or a dataset directory")
    keys = tuple(args.fit_key) if args.fit_key else CALIBRATED_KEYS_DEFAULT
    if keys == ("none",):
        keys = ()
    result = calibrate_rig(args.rig, friction, datasets, compensator=compensator, keys=keys, seed=args.seed,
                           max_nfev=args.max_evaluations, check_space=not args.force,
                           log=None if args.quiet else (lambda line: print(line, flush=True)))
    rig_path, side = write_calibration(result, args.out)
    for k, c in result.calibrated.items():
        print(f"{k}: {c['start']:.6g} -> {c['final']:.6g}")
    for lab, r in result.residuals.items():
        print(f"loop residual {lab}: RMS {r['rms_start_rad'] * 57.29577951308232:.4f}° -> "
              f"{r['rms_final_rad'] * 57.29577951308232:.4f}°")
    print(f"rig: {rig_path}; details: {side}")
    return 0
