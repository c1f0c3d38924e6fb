"""``dhcvt robustness``: validate a compensator on N rigs drawn within tolerances around a rig file."""

from __future__ import annotations

import argparse

COMMAND = ("robustness",)
HELP = ("run the validation (staircase and CPA, compensation off and on) on N rigs drawn within tolerances; "
        "table, distributions, pass fraction and what the failures correlate with")


def register(parser: argparse.ArgumentParser) -> None:
    from dhcvt.validation.rig_sampling import DISTRIBUTIONS

    parser.add_argument("compensator", metavar="COMP.json", help="hysteresis compensator (dhcvt fit hysteresis)")
    parser.add_argument("--friction", metavar="FRICTION.json",
                        help="identified friction (dhcvt fit friction) for the input-motor feed-forward runs")
    parser.add_argument("--rig", required=True, metavar="RIG.toml",
                        help="nominal rig file (e.g. from dhcvt calibrate; as-built or as-simulated by name)")
    parser.add_argument("--vary", action="append", required=True, metavar="KEY=±P%",
                        help="dotted rig key and its relative tolerance (repeatable), e.g. "
                             "reconfiguration.gearbox_backlash_rad=±20%% (+- works for ±)")
    parser.add_argument("--n", type=int, required=True, help="number of rigs")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws and the simulator noise (default 0)")
    parser.add_argument("--distribution", choices=DISTRIBUTIONS, default="uniform",
                        help="uniform within ±P, or normal with σ = P/2 clipped to ±P (default uniform)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="Dask distributed scheduler (e.g. tcp://host:8786); default local worker processes")
    parser.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    parser.add_argument("--keep-datasets", action="store_true", help="keep every run's datasets under DIR/runs/")
    parser.add_argument("--quick", action="store_true",
                        help="the shortened plans of `dhcvt demo --quick` (default: those of `dhcvt demo`)")
    parser.add_argument("--staircase-option", action="append", metavar="KEY=VALUE",
                        help="staircase plan option (repeatable), overriding the profile's")
    parser.add_argument("--cpa-option", action="append", metavar="KEY=VALUE",
                        help="cpa plan option (repeatable), overriding the profile's")
    parser.add_argument("--force", action="store_true",
                        help="start even when the file systems have less free space than the datasets may need")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="study directory; started again with the same arguments, it finishes what is missing")


def run(args: argparse.Namespace) -> int:
    from dhcvt.commands.validate import _options
    from dhcvt.validation.pipeline import DEMO_PROFILES
    from dhcvt.validation.robustness import run_study

    profile = DEMO_PROFILES["quick" if args.quick else "full"]
    staircase = {**profile["staircase"], **_options(args.staircase_option, "--staircase-option")}
    cpa = {**profile["cpa"], **_options(args.cpa_option, "--cpa-option")}
    result = run_study(
        args.out, compensator=args.compensator, friction=args.friction, rig=args.rig, tolerances=args.vary,
        n=args.n, seed=args.seed, distribution=args.distribution, scheduler=args.scheduler, workers=args.workers,
        keep_datasets=args.keep_datasets, staircase_options=staircase, cpa_options=cpa,
        log=lambda line: print(line, flush=True), check_space=not args.force,
    )
    s = result.summary
    print(f"pass fraction: {s['pass_fraction']:.3f} of {s['n_rigs']} rigs ({len(result.ran)} run now, "
          f"{len(result.skipped)} from before)")
    for name, c in s["checks"].items():
        print(f"  {c['pass_fraction']:.3f}  {name}")
    for st in s["metrics"].values():
        if st.get("n"):
            print(f"  {st['description']}: median {st['median']:.4g}, 5-95 % [{st['p05']:.4g}, {st['p95']:.4g}]")
    if s["failures_correlate_most_with"]:
        key = s["failures_correlate_most_with"]
        print(f"failures correlate most with {key} (r = {s['correlations'][key]['failure_correlation']:.2f})")
    print(f"table: {args.out}/table.csv; summary: {args.out}/summary.json; report: {args.out}/report.html")
    return 0
