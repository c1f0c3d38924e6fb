"""Overhead of the run loop (interlocks + dataset writer) over a bare control loop.

Run: ``python benchmarks/bench_run_loop.py [--plan cpa] [--seconds 20] [--repeat 3]``

Measured in the same run, best of ``--repeat``, on SimRig (as-built, seed 0):

1. bare loop: ``read → plan.step → write → advance`` with nothing else (the baseline);
2. ``run_plan`` with every truth channel logged (the default);
3. ``run_plan`` with ``truth_channels=()`` (no truth columns);

and, separately, the writer alone (a 36-column row). Each is timed over S s of run time and
over a single period; the per-period cost is the difference over S/dt periods, so the fixed
set-up (plan start, git provenance, metadata writes) cancels. It prints per-period costs and ratios to the baseline,
which stay comparable on a shared machine.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from pathlib import Path

from acquisition.backends import make_rig
from acquisition.dataset_writer import DatasetWriter
from acquisition.plan import RigInfo
from acquisition.plans import make_plan
from acquisition.run_loop import run_plan


def best_of(repeat: int, fn) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", default="cpa")
    ap.add_argument("--seconds", type=float, default=10.0, help="run time of the short measurement, s")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-run-loop-"))
    counter = iter(range(10**6))

    def bare(seconds: float) -> None:
        rig, plan = make_rig("sim"), make_plan(args.plan)
        plan.start(RigInfo(rig.control_period_s, rig.encoders, rig.parameters))
        for _ in range(int(round(seconds / 0.001))):
            step = plan.step(rig.read())
            rig.write(step.command)
            rig.advance()
        rig.close()

    def looped(seconds: float, truth) -> None:
        rig, plan = make_rig("sim"), make_plan(args.plan)
        run_plan(rig, plan, tmp / f"r{next(counter)}", progress=False, max_duration_s=seconds,
                 truth_channels=truth)
        rig.close()

    # each variant over S s of run time and over one period (its fixed set-up: plan start, git
    # provenance, metadata writes); the per-period cost is the difference over S/dt periods.
    # (The same S for all: the plans have phases of different cost, so lengths must match.)
    s1 = args.seconds
    n = int(round(s1 / 0.001))
    results = {}
    for label, fn in [("bare loop", bare),
                      ("run_plan, all truth", lambda s: looped(s, None)),
                      ("run_plan, no truth", lambda s: looped(s, ()))]:
        t_fixed = best_of(args.repeat, lambda: fn(0.001))
        t1 = best_of(args.repeat, lambda: fn(s1))
        results[label] = (t1 - t_fixed) / n, t1

    cols = ("t_s", "flywheel_counts", "load_counts", "motor_counts") + tuple(f"c{i}_rad" for i in range(32))
    row = (0.0, 1, 2, 3) + tuple(0.1 * i + 1 / 3 for i in range(32))
    enc = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}

    def writer() -> None:
        with DatasetWriter(tmp / f"w{next(counter)}", cols, experiment="bench", parameters={}, encoders=enc) as w:
            for k in range(n):
                w.append((k * 0.001,) + row[1:])

    t_writer = best_of(args.repeat, writer) / n
    shutil.rmtree(tmp, ignore_errors=True)

    base = results["bare loop"][0]
    print(f"plan {args.plan!r}, per-period cost over {s1} s of run time, best of {args.repeat}")
    for label, (per, t1) in results.items():
        print(f"  {label:<22} {per * 1e6:7.1f} us/period  real-time factor {0.001 / per:6.1f}  "
              f"x{per / base:.2f} of bare   (whole {s1} s run: {t1:.2f} s wall)")
    print(f"  writer alone, 36 cols  {t_writer * 1e6:7.1f} us/row        x{t_writer / base:.2f} of bare")


if __name__ == "__main__":
    main()
