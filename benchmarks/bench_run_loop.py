"""Overhead of the run loop (interlocks + dataset writer) over a bare control loop.

Run: ``python benchmarks/bench_run_loop.py [--plan cpa] [--seconds 20] [--repeat 3]``

Measured in the same run, best of ``--repeat``, on SimRig (as-built, seed 0):

1. bare loop: ``read → plan.step → write → advance`` with nothing else (the baseline);
2. ``run_plan`` with every truth channel logged (the default);
3. ``run_plan`` with ``truth_channels=()`` (no truth columns);

and, separately, the writer alone (rows per second for a 36-column row). It prints real-time
factors and the ratios to the baseline, which stay comparable on a shared machine.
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
    ap.add_argument("--seconds", type=float, default=20.0, help="run time per measurement, s")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-run-loop-"))
    n_periods = int(round(args.seconds / 0.001))

    def bare() -> None:
        rig, plan = make_rig("sim"), make_plan(args.plan)
        plan.start(RigInfo(rig.control_period_s, rig.encoders, rig.parameters))
        for _ in range(n_periods):
            step = plan.step(rig.read())
            rig.write(step.command)
            rig.advance()
        rig.close()

    counter = iter(range(10**6))

    def looped(truth) -> None:
        rig, plan = make_rig("sim"), make_plan(args.plan)
        run_plan(rig, plan, tmp / f"r{next(counter)}", progress=False, max_duration_s=args.seconds,
                 truth_channels=truth)
        rig.close()

    t_bare = best_of(args.repeat, bare)
    t_all = best_of(args.repeat, lambda: looped(None))
    t_none = best_of(args.repeat, lambda: looped(()))

    cols = ("t_s", "flywheel_counts", "load_counts", "motor_counts") + tuple(f"c{i}_rad" for i in range(32))
    row = (0.0, 1, 2, 3) + tuple(0.1 * i + 1 / 3 for i in range(32))
    enc = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}

    def writer() -> None:
        with DatasetWriter(tmp / f"w{next(counter)}", cols, experiment="bench", parameters={}, encoders=enc) as w:
            for k in range(n_periods):
                w.append((k * 0.001,) + row[1:])

    t_writer = best_of(args.repeat, writer)
    shutil.rmtree(tmp, ignore_errors=True)

    print(f"plan {args.plan!r}, {args.seconds} s of run time, best of {args.repeat}")
    print(f"  bare loop                 real-time factor {args.seconds / t_bare:7.1f}")
    print(f"  run_plan, all truth       real-time factor {args.seconds / t_all:7.1f}   time x{t_all / t_bare:.2f} of bare")
    print(f"  run_plan, no truth        real-time factor {args.seconds / t_none:7.1f}   time x{t_none / t_bare:.2f} of bare")
    print(f"  writer alone, 36 columns  {n_periods / t_writer:9.0f} rows/s "
          f"({t_writer / t_bare:.2f} of the bare loop's time)")


if __name__ == "__main__":
    main()
