"""``dhcvt acquire PLAN``: run an experiment plan on a rig backend and log it as a dataset."""

from __future__ import annotations

import argparse
import sys
from typing import Any

COMMAND = ("acquire",)
HELP = "run an experiment plan on a rig backend (simulator or rig) and log it as a dataset"


def _plan_names() -> tuple[str, ...]:
    from dhcvt.acquisition.plans import PLAN_NAMES

    return tuple(PLAN_NAMES)


def _plans_epilog() -> str:
    from dhcvt.acquisition.plans import PLAN_NAMES, plan_summary

    width = max(len(n) for n in PLAN_NAMES)
    lines = ["plans:"]
    for name in PLAN_NAMES:
        summary = plan_summary(name).removeprefix(f"``{name}``:").strip()
        lines.append(f"  {name:<{width}}  {summary}")
    lines += [
        "",
        "Plan options are the fields of the plan's options (see the plan's documentation);",
        "give them as --option KEY=VALUE, e.g. --option speeds_rad_per_s=30,20.",
        "On an interlock trip, Ctrl-C or an error the rig is put in its safe state first",
        "(drive off, reconfiguration motor unpowered), then the dataset is closed 'aborted'.",
        "A write the disk refuses (full, read-only, I/O error) ends the run the same way; the",
        "message names the dataset and the rows kept. A run whose dataset may not fit on the",
        "output file system is refused before it starts (--force starts it anyway).",
    ]
    return "\n".join(lines)


def register(parser: argparse.ArgumentParser) -> None:
    from dhcvt.acquisition.backends import BACKEND_NAMES

    names = _plan_names()
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _plans_epilog()
    parser.add_argument("plan", metavar="PLAN", choices=names, help=f"experiment plan: {', '.join(names)}")
    parser.add_argument("--backend", required=True, choices=BACKEND_NAMES, help="rig backend")
    parser.add_argument(
        "--rig", default=None, metavar="as-built|as-simulated|FILE.toml",
        help="rig parameter set (simulator; default: the backend's, 'as-built')",
    )
    parser.add_argument("--seed", type=int, default=None, help="simulator noise seed (default: the backend's, 0)")
    parser.add_argument("--address", default=None, help="network address of a remote target")
    parser.add_argument("--key-file", default=None, metavar="FILE",
                        help="pre-shared key of a remote target that authenticates every datagram (HMAC-SHA256)")
    parser.add_argument("--out", required=True, metavar="DIR", help="new dataset directory")
    parser.add_argument(
        "--option", action="append", default=[], metavar="KEY=VALUE",
        help="plan option (repeatable)",
    )
    parser.add_argument(
        "--truth", default="all", metavar="all|none|NAME,NAME",
        help="simulator truth channels to log as truth_* columns (default: all)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--force", action="store_true",
        help="start even when the output file system has less free space than the dataset may need",
    )


def parse_truth(text: str) -> tuple[str, ...] | None:
    """``'all'`` → ``None`` (every channel), ``'none'`` → ``()``, ``'a,b'`` → ``('a', 'b')``."""
    text = text.strip()
    if text == "all":
        return None
    if text == "none":
        return ()
    names = tuple(n.strip().removeprefix("truth_") for n in text.split(",") if n.strip())
    if not names:
        raise ValueError(f"--truth {text!r}: expected 'all', 'none' or channel names separated by commas")
    return names


def parse_options(items: list[str]) -> dict[str, str]:
    """``['a=1', 'b=x,y']`` → ``{'a': '1', 'b': 'x,y'}`` (values stay strings; plans convert)."""
    options: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--option {item!r}: expected KEY=VALUE")
        if key in options:
            raise ValueError(f"--option {key!r} given twice")
        options[key] = value.strip()
    return options


def require_run_space(out: str, plan: Any, rig: Any, truth: tuple[str, ...] | None) -> None:
    """Refuse a run whose dataset may not fit on the file system of ``out`` (before the rig moves)."""
    from dhcvt.acquisition.rig import SIMULATOR_TRUTH_CHANNELS
    from dhcvt.acquisition.run_loop import planned_dataset_bytes
    from dhcvt.datasets.space import require_free_space

    keys = truth if truth is not None else tuple(getattr(rig, "truth_channels", SIMULATOR_TRUTH_CHANNELS))
    bits = max(int(spec.counter_bits) for spec in rig.encoders.values())
    need = planned_dataset_bytes(plan, float(rig.control_period_s), keys, counter_bits=bits)
    require_free_space(out, need, what=f"the {plan.name} dataset ({plan.duration_s():g} s at "
                                       f"{1 / float(rig.control_period_s):g} Hz)")


def run(args: argparse.Namespace) -> int:
    from dhcvt.acquisition.backends import make_rig
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.run_loop import run_plan

    plan = make_plan(args.plan, **parse_options(args.option))
    parse_truth(args.truth)  # reject a bad --truth before building the rig
    rig_kwargs = {"address": args.address, "key_file": args.key_file}
    if args.rig is not None:
        rig_kwargs["rig"] = args.rig
    if args.seed is not None:
        rig_kwargs["seed"] = args.seed
    rig = make_rig(args.backend, **rig_kwargs)
    try:
        if not args.force:
            require_run_space(args.out, plan, rig, parse_truth(args.truth))
        result = run_plan(
            rig, plan, args.out, progress=not args.quiet, truth_channels=parse_truth(args.truth),
            extra_meta={"acquire": {"backend": args.backend, "rig": args.rig, "seed": args.seed,
                                    "options": parse_options(args.option)}},
        )
        link = getattr(rig, "link_summary", None)
        link_text = link() if callable(link) else None
    finally:
        rig.close()
    summary = f"{result.path}: {result.status}, {result.n_rows} rows, {result.run_time_s:.3f} s of run time"
    if link_text:
        summary += f"\n{link_text}"
    if result.complete:
        print(summary)
        return 0
    print(summary, file=sys.stdout)
    print(f"dhcvt: run aborted: {result.reason}", file=sys.stderr)
    return 1
