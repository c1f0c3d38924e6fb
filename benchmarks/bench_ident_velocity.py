"""Per-sample cost of the velocity estimators against filterpy's KalmanFilter.

Run: ``python benchmarks/bench_ident_velocity.py [--samples 20000] [--repeat 3]``

Measured in the same run, best of ``--repeat``, on the same quantised angle sequence:

1. baseline: filterpy ``KalmanFilter.predict(); update(z)`` per sample (the textbook path);
2. :class:`ident.velocity.OnlineVelocityEstimator.update` (steady-state gain, plain floats);
3. a bare Python loop calling a function that returns its argument (the floor of any per-call
   Python code).

It prints microseconds per sample, the share of a 1 ms control period, and the ratios to the
baseline; the ratios stay comparable on a shared machine.

Then the offline smoother on the same angles: filterpy's ``batch_filter`` + ``rts_smoother``
(baseline) against :func:`ident.velocity.smooth_velocity` (the same arithmetic compiled), and
the largest difference of their velocities.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from filterpy.kalman import KalmanFilter

from dhcvt.ident.velocity import (
    SMOOTH_JERK_PSD_DEFAULT_RAD2_PER_S5,
    OnlineVelocityEstimator,
    constant_acceleration_model,
    smooth_velocity,
)


def best_of(repeat: int, fn) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    dt, cpr = 1e-3, 2000
    step = 2 * math.pi / cpr
    t = np.arange(args.samples) * dt
    angles = [float(x) for x in np.floor((20 * t + np.sin(3 * t)) / step) * step]

    est = OnlineVelocityEstimator(dt, cpr)

    def run_online() -> None:
        est.reset(angles[0])
        update = est.update
        for a in angles:
            update(a)

    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.F, kf.Q = constant_acceleration_model(dt, est.jerk_psd_rad2_per_s5)
    kf.H = np.array([[1.0, 0.0, 0.0]])
    kf.R = np.array([[step * step / 12]])

    def run_filterpy() -> None:
        kf.x = np.array([angles[0], 0.0, 0.0])
        kf.P = np.eye(3)
        for a in angles:
            kf.predict()
            kf.update(a)

    def ident(x: float) -> float:
        return x

    def run_floor() -> None:
        for a in angles:
            ident(a)

    base = best_of(args.repeat, run_filterpy)
    online = best_of(args.repeat, run_online)
    floor = best_of(args.repeat, run_floor)
    n = args.samples
    for name, sec in (("filterpy predict+update (baseline)", base), ("OnlineVelocityEstimator.update", online),
                      ("bare Python call (floor)", floor)):
        us = sec / n * 1e6
        print(f"{name:38s} {us:8.3f} µs/sample  {us / 1000:7.3%} of 1 ms   ratio to baseline {sec / base:7.4f}")

    z = np.asarray(angles)
    r = step * step / 12
    q = SMOOTH_JERK_PSD_DEFAULT_RAD2_PER_S5
    F, Q = constant_acceleration_model(dt, q)
    result: dict[str, np.ndarray] = {}

    def run_filterpy_rts() -> None:
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.H = np.array([[1.0, 0.0, 0.0]])
        kf.R = np.array([[r]])
        v0 = (z[5] - z[0]) / (5 * dt)
        kf.x = np.array([z[0], v0, 0.0])
        kf.P = np.diag([r, 1.0e2 + v0 * v0, 1.0e6])
        Fs = [np.eye(3)] + [F] * (n - 1)
        Qs = [np.zeros((3, 3))] + [Q] * (n - 1)
        means, covs, _, _ = kf.batch_filter(z, Fs=Fs, Qs=Qs)
        result["filterpy"] = np.asarray(kf.rts_smoother(means, covs, Fs=Fs, Qs=Qs)[0]).reshape(n, 3)[:, 1]

    def run_compiled_rts() -> None:
        result["compiled"] = smooth_velocity(t, z, cpr)[1]

    smooth_velocity(t[:10], z[:10], cpr)  # compiled (or loaded from the cache) before timing
    rts_base = best_of(args.repeat, run_filterpy_rts)
    rts = best_of(args.repeat, run_compiled_rts)
    diff = float(np.max(np.abs(result["compiled"] - result["filterpy"])))
    for name, sec in (("filterpy batch_filter+rts_smoother", rts_base), ("smooth_velocity (compiled)", rts)):
        print(f"{name:38s} {sec / n * 1e6:8.3f} µs/sample  ratio to filterpy {sec / rts_base:7.4f}")
    print(f"largest velocity difference {diff:.2e} rad/s")


if __name__ == "__main__":
    main()
