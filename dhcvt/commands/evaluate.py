"""``dhcvt evaluate DATASET... [--rig FILE.toml] --out DIR``: validation metrics and report of existing logs.

The metrics, acceptance checks, figures, ``metrics.json`` and ``report.html`` that ``dhcvt
validate`` writes for its own runs, computed from CPA and staircase datasets that already exist
(recorded earlier, on any rig, or imported); library :mod:`dhcvt.validation.evaluate`. A
dataset's label is its directory name (``cpa-off``, ``staircase-hysteresis``, ... select the
acceptance checks) or ``LABEL=PATH``.
"""

from __future__ import annotations

import argparse

COMMAND = ("evaluate",)
HELP = "metrics, acceptance checks, figures and HTML report of existing CPA/staircase datasets"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("datasets", nargs="+", metavar="DATASET",
                        help="dataset directory, or LABEL=DIR (labels such as cpa-off select the checks)")
    parser.add_argument("--rig", metavar="FILE.toml",
                        help="partial rig file (inertias, ratio map, encoders); its keys win over the datasets'")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--no-figures", action="store_true", help="no figures (the report then has none)")


def run(args: argparse.Namespace) -> int:
    from dhcvt.validation.evaluate import evaluate_datasets
    from dhcvt.validation.pipeline import format_summary

    result = evaluate_datasets(args.datasets, args.out, rig=args.rig, figures=not args.no_figures)
    print(format_summary(result.metrics, result.checks))
    for label, m in result.metrics.items():
        for key, why in (m.get("not_measured") or {}).items():
            print(f"  {label}: {key} not measured: {why}")
    print(f"metrics: {args.out}/metrics.json; report: {result.report}")
    return 0
