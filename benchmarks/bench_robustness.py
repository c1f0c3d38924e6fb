"""Throughput of a robustness study: validation runs per second per core.

Run: ``python benchmarks/bench_robustness.py [--n 4] [--workers 2] [--motion-time-s 30] [--quick]``

A robustness study (``dhcvt robustness``) is N independent closed-loop validations; its speed is
set by the closed-loop simulation itself. Measured in one process, on the as-built rig:

1. one ``cpa`` run (``run_validation`` with that run only), in this process: its wall time and
   real-time factor (simulated seconds per wall second) — with the control on the target side
   compiled, this is the number that should drop;
2. **baseline**: one rig's validation (staircase and CPA, compensation off and on: 4 runs),
   serially in this process: runs per second on one core;
3. **study**: ``run_study`` over ``--n`` rigs on ``--workers`` local worker processes, the same
   4 runs per rig. Runs per second per core = runs / wall time / workers.

The ratio study/baseline (per core) is the efficiency of the study machinery (process start-up,
task transport, result writing); on a machine shared with others, wall time also counts waiting
for a core (the CPU time of this process is printed beside it), so compare the ratio, not the
absolute numbers.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _compensator(path: Path) -> Path:
    """A small PI compensator fitted on a play-operator loop (1.8° of sphere-angle lag)."""
    from dhcvt import hysteresis
    from dhcvt.hysteresis.play import play_operator

    N, phi0 = 201.57142857142856, 0.8712735655310914
    k = np.arange(4000)
    u = 140.0 * np.sin(2 * np.pi * k / 1000) * (1 - k / 5000)
    z, _ = play_operator(u, np.array([np.deg2rad(1.8) * N]))
    est = hysteresis.PrandtlIshlinskii(n_operators=8).fit(u, phi0 + z[:, 0] / N)
    hysteresis.save_compensator(path, est, input_name="motor_angle_rad", input_unit="rad",
                                output_name="sphere_angle_rad", output_unit="rad")
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4, help="rigs in the study (default 4)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    ap.add_argument("--motion-time-s", type=float, default=30.0, help="CPA motion phase, s (default 30: the 40 s run)")
    ap.add_argument("--quick", action="store_true", help="the demo's quick staircase (default: the full demo's)")
    args = ap.parse_args()

    from dhcvt.acquisition.plans import make_plan
    from dhcvt.validation.pipeline import DEMO_PROFILES
    from dhcvt.validation.robustness import run_study
    from dhcvt.validation.runs import ValidationRun, run_validation

    profile = DEMO_PROFILES["quick" if args.quick else "full"]
    cpa_opts = {"motion_time_s": args.motion_time_s}
    cpa_s = make_plan("cpa", **cpa_opts).duration_s()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        comp = _compensator(root / "comp.json")
        runs = [ValidationRun("cpa-off", "cpa", tuple(cpa_opts.items()))]
        # warm-up (numba cache load, imports), then the timed runs
        run_validation(root / "warm", compensator=comp, runs=runs, progress=False, figures=False, truth_channels=())
        t0 = time.perf_counter()
        run_validation(root / "cpa", compensator=comp, runs=runs, progress=False, figures=False, truth_channels=())
        cpa_wall_s = time.perf_counter() - t0
        t0, c0 = time.perf_counter(), time.process_time()
        base = run_validation(root / "base", compensator=comp, progress=False, figures=False, truth_channels=(),
                              staircase_options=profile["staircase"], cpa_options=cpa_opts)
        base_s, base_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        t0 = time.perf_counter()
        res = run_study(root / "study", compensator=comp, rig="as-built", n=args.n, seed=0, workers=args.workers,
                        tolerances=["input_friction.coulomb_torque_Nm=±30%", "reconfiguration.gearbox_backlash_rad=±20%"],
                        staircase_options=profile["staircase"], cpa_options=cpa_opts, figures=False)
        study_s = time.perf_counter() - t0
    n_base = len(base.metrics)
    n_runs = sum(len(r["metrics"]) for r in res.results)
    base_rate = n_base / base_s
    study_rate = n_runs / study_s / args.workers
    print(f"one {cpa_s:.0f} s CPA run: {cpa_wall_s:.2f} s wall ({cpa_s / cpa_wall_s:.1f}x real time)")
    print(f"baseline: one rig's {n_base} runs serially in {base_s:.1f} s wall ({base_cpu_s:.1f} s CPU): "
          f"{base_rate:.3f} runs/s on one core")
    print(f"study: {args.n} rigs, {n_runs} runs on {args.workers} workers in {study_s:.1f} s wall: "
          f"{study_rate:.3f} runs/s per core")
    print(f"ratio study/baseline per core: {study_rate / base_rate:.2f}")


if __name__ == "__main__":
    main()
