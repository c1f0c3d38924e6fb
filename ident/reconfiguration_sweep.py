"""Reconfiguration friction from constant-velocity motor sweeps (report §2.2.3).

In the ``friction-sweep`` plan the motor runs at constant velocities ±v across the stroke. At
constant velocity the motor torque is friction plus the position-dependent gravity/compensator
residual g(θ): τ±(θ) = ±F(v) + g(θ). At equal motor positions, F(v) = (τ+(θ) − τ−(θ))/2 and
g(θ) = (τ+(θ) + τ−(θ))/2; F(v) is the stroke average, then fitted with F_c + F_v·v
(+ optional Stribeck (F_s − F_c)·exp(−(v/v_s)²)). Note that an asymmetric friction (F+ ≠ F−)
cannot be told from gravity this way: only their sum and g + (F+ − F−)/2 are identifiable.

Torques are at the motor shaft. Uncertainties: from the fit's covariance, inflated by the Birge
ratio (√χ²_red when > 1) so that scatter between velocities shows in the 95 % intervals.

This module never reads a ``truth_`` column.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.ident._fit_support import _angle, _column, _contiguous, _t95, _wls
from dhcvt.ident.errors import IdentificationError
from dhcvt.ident.friction_result import FrictionEstimate, SweepLevel
from dhcvt.ident.speed_channel import window_slope

# Friction sweeps → reconfiguration friction
# --------------------------------------------------------------------------------------------


def windup_travel_rad(travel_rad: ArrayLike, torque_Nm: ArrayLike, *, bin_rad: float = 1.0,
                      fraction: float = 0.1) -> float:
    """Motor travel after a reversal until the torque has stopped winding up, rad.

    After a reversal the motor first takes up the backlash and winds up the compliance (belt,
    flex arm) until the contact friction has reversed: the torque climbs steeply with travel
    (≈ 20 rad of motor travel in the as-built simulator: 2·F_c/k_flex-arm·N plus the backlash).
    The torque is averaged in ``bin_rad`` bins of travel; the wind-up ends at the first bin
    after the steepest one whose slope |dτ/dθ| is below ``fraction`` of the steepest slope.

    Parameters
    ----------
    travel_rad : array_like
        |θ − θ_start| since the reversal, rad (non-decreasing).
    torque_Nm : array_like
        Motor torque, N·m.

    Returns
    -------
    float
        Travel to skip, rad (0 if no knee is visible: the slope never drops below the fraction).
    """
    s = np.asarray(travel_rad, dtype=float)
    tq = np.asarray(torque_Nm, dtype=float)
    if s.size < 4 or s[-1] < 4 * bin_rad:
        return 0.0
    edges = np.arange(0.0, s[-1] + bin_rad, bin_rad)
    idx = np.digitize(s, edges) - 1
    counts = np.bincount(idx, minlength=edges.size)
    sums = np.bincount(idx, weights=tq, minlength=edges.size)
    keep = counts > 0
    centres = (edges + 0.5 * bin_rad)[keep]
    means = sums[keep] / counts[keep]
    if means.size < 4:
        return 0.0
    slope = np.abs(np.gradient(means, centres))
    half = max(2, slope.size // 2)
    k_max = int(np.argmax(slope[:half]))
    after = np.nonzero(slope[k_max:] < fraction * slope[k_max])[0]
    if after.size == 0:
        return 0.0  # the slope never drops: no wind-up knee, nothing to skip
    return float(centres[k_max + after[0]] + 0.5 * bin_rad)


def _sweep_segments(
    ds: Any, *, skip_angle_rad: float, settle_s: float, velocity_tolerance: float
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(commanded velocity, motor angle, motor torque) of each constant-velocity stretch,
    without its start: the larger of ``settle_s``, ``skip_angle_rad`` of travel and the
    detected wind-up (:func:`windup_travel_rad`) plus one bin."""
    t = _column(ds, "t_s").astype(float)
    v_cmd = _column(ds, "motor_velocity_cmd_rad_per_s").astype(float)
    tau = _column(ds, "motor_torque_Nm").astype(float)
    th = _angle(ds, "motor")
    # Constant, non-zero commanded velocity (to a relative tolerance) over a stretch.
    nonzero = np.abs(v_cmd) > 1e-9
    same = np.zeros(t.size, dtype=bool)
    same[1:] = np.abs(v_cmd[1:] - v_cmd[:-1]) <= 1e-6 * np.maximum(np.abs(v_cmd[1:]), 1e-9)
    segs = []
    for start, stop in _contiguous(nonzero & same):
        v = float(np.median(v_cmd[start:stop]))
        travel = np.abs(th[start:stop] - th[start])
        windup = windup_travel_rad(travel, tau[start:stop])
        skip_travel = max(skip_angle_rad, windup + 1.0 if windup > 0 else 0.0)
        settled = int(np.searchsorted(t[start:stop], t[start] + settle_s, side="left"))  # in time, actual stamps
        a = start + max(settled, int(np.searchsorted(travel, skip_travel)))
        if stop - a < 20:
            continue
        # measured velocity must follow the command (no saturation, no stick-slip)
        w = window_slope(t[a:stop], th[a:stop], 0.02)
        ok = np.abs(w - v) <= velocity_tolerance * abs(v)
        if ok.mean() < 0.5:
            continue
        segs.append((v, th[a:stop][ok], tau[a:stop][ok]))
    return segs


def _reconfiguration_levels(
    segs: list[tuple[float, np.ndarray, np.ndarray]], bin_width_rad: float
) -> tuple[list[SweepLevel], list[tuple[float, float]]]:
    speeds = sorted({round(abs(v), 9) for v, _, _ in segs})
    levels: list[SweepLevel] = []
    grav_num: dict[int, list[float]] = {}
    for speed in speeds:
        pos = [(th, tq) for v, th, tq in segs if v > 0 and round(abs(v), 9) == speed]
        neg = [(th, tq) for v, th, tq in segs if v < 0 and round(abs(v), 9) == speed]
        if not pos or not neg:
            continue
        th_p = np.concatenate([p[0] for p in pos])
        tq_p = np.concatenate([p[1] for p in pos])
        th_n = np.concatenate([n[0] for n in neg])
        tq_n = np.concatenate([n[1] for n in neg])
        lo = max(th_p.min(), th_n.min())
        hi = min(th_p.max(), th_n.max())
        if hi - lo < 2 * bin_width_rad:
            continue
        # Bins on a grid aligned to multiples of the width, shared by all velocity levels.
        edges = np.arange(math.floor(lo / bin_width_rad), math.ceil(hi / bin_width_rad) + 1) * bin_width_rad
        ip = np.digitize(th_p, edges)
        in_ = np.digitize(th_n, edges)
        diffs = []
        for b in range(1, edges.size):
            if edges[b - 1] < lo or edges[b] > hi:
                continue  # only bins both directions cover completely
            mp, mn = ip == b, in_ == b
            if mp.sum() < 3 or mn.sum() < 3:
                continue
            up, dn = float(tq_p[mp].mean()), float(tq_n[mn].mean())
            diffs.append(0.5 * (up - dn))
            key = int(math.floor(edges[b - 1] / bin_width_rad))
            grav_num.setdefault(key, []).append(0.5 * (up + dn))
        if len(diffs) < 2:
            continue
        d = np.array(diffs)
        levels.append(
            SweepLevel(
                velocity_rad_per_s=float(speed),
                friction_torque_Nm=float(d.mean()),
                std_Nm=float(d.std(ddof=1) / math.sqrt(d.size)),
                n_bins=int(d.size),
            )
        )
    gravity = sorted(((k + 0.5) * bin_width_rad, float(np.mean(v))) for k, v in grav_num.items())
    return levels, gravity


def fit_friction_sweep(
    levels: Sequence[SweepLevel], *, stribeck: bool = False
) -> FrictionEstimate:
    """Coulomb + viscous (+ Stribeck) law through the sweep levels F(v_j), at the motor shaft.

    F(v) = F_c + F_v·v (+ F_s·exp(−(v/v_s)²), v_s by a bounded 1-D search; needs ≥ 5 levels).
    """
    from scipy.optimize import minimize_scalar

    if len(levels) < 2:
        raise IdentificationError(
            f"reconfiguration friction needs sweeps at 2 or more velocities in both directions, got {len(levels)}"
        )
    v = np.array([lv.velocity_rad_per_s for lv in levels])
    F = np.array([lv.friction_torque_Nm for lv in levels])
    s = np.array([max(lv.std_Nm, 1e-9) for lv in levels])
    v_s = None
    if stribeck:
        if len(levels) < 5:
            raise IdentificationError(
                f"a Stribeck fit needs sweeps at 5 or more velocities, got {len(levels)} "
                "(friction-sweep option 'velocities_rad_per_s')"
            )

        def cost(log_vs: float) -> float:
            X = np.column_stack([np.ones_like(v), v, np.exp(-((v / math.exp(log_vs)) ** 2))])
            th, *_ = np.linalg.lstsq(X / s[:, None], F / s, rcond=None)
            return float((((F - X @ th) / s) ** 2).sum())

        res = minimize_scalar(cost, bounds=(math.log(v.min() / 10), math.log(v.max())), method="bounded")
        v_s = math.exp(float(res.x))
        X = np.column_stack([np.ones_like(v), v, np.exp(-((v / v_s) ** 2))])
    else:
        X = np.column_stack([np.ones_like(v), v])
    theta, cov, dof, rms = _wls(X, F, s)
    tq = _t95(dof)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    est: dict[str, Any] = dict(
        shaft="motor",
        coulomb_torque_Nm=float(theta[0]),
        viscous_Nm_s_per_rad=float(theta[1]),
        coulomb_ci95=(float(theta[0] - tq * sd[0]), float(theta[0] + tq * sd[0])),
        viscous_ci95=(float(theta[1] - tq * sd[1]), float(theta[1] + tq * sd[1])),
        coulomb_std=float(sd[0]),
        viscous_std=float(sd[1]),
        n_points=len(levels),
        residual_rms_Nm=rms,
        method="constant-velocity sweeps, (τ+ − τ−)/2 at equal motor angles, WLS over velocities",
    )
    if v_s is not None:
        est.update(
            stribeck_torque_Nm=float(theta[2]),
            stribeck_velocity_rad_per_s=v_s,
            stribeck_ci95=(float(theta[2] - tq * sd[2]), float(theta[2] + tq * sd[2])),
        )
    return FrictionEstimate(**est)


# --------------------------------------------------------------------------------------------
# Entry point for datasets
# --------------------------------------------------------------------------------------------


