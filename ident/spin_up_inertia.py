"""Inertia where a known torque acts: the drill's spin-ups in spin-down datasets.

The drill's spin-ups give the inertias without CAD: τ_drive = J_k·(ω̇ + α_k + β_k·ω) with the
coast rates α_k, β_k of the same ratio (:mod:`dhcvt.ident.coast_down`), and J_k = J_in +
r_k²·J_load (:func:`fit_spin_up_inertia`, :class:`InertiaEstimate`). The friction fit scales
its torques with the identified inertia where one is found (``--inertia identified``, the
default where the datasets allow it) or the rig's (``--inertia rig``), the other beside it.

This module never reads a ``truth_`` column.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from dhcvt.ident._fit_support import _angle, _column, _t95, _wls
from dhcvt.ident.friction_result import CoastDownFit, InertiaEstimate
from dhcvt.ident.segments import find_spin_ups

SPIN_DOWN_SPIN_UP_PHASE = 2


def _ls_ratio(th_f: np.ndarray, th_l: np.ndarray) -> float:
    x = th_f - th_f.mean()
    sxx = float(x @ x)
    return float(x @ (th_l - th_l.mean()) / sxx) if sxx > 0 else float("nan")


def _speed_channel_spin_ups(
    ds: Any, coasts: Sequence[CoastDownFit], trim_s: float, ratio_match: float,
    envelope: tuple[float, float] | None,
) -> list[tuple[float, float, float, float, float]]:
    """Per spin-up (J, σ_J, r, Σres², Στ²) of a log with a speed channel instead of the encoders.

    The spin-up equation integrated from the window's start, so the noisy speed is never
    differentiated (trapezoids on the actual time stamps):
    ∫τ dt = J·[(ω − ω_a) + α·(t − t_a) + β·∫ω dt] + c, with c absorbing the error of ω_a.
    The ratio is the logged ``ratio_measured`` or, without one, 0 (the flywheel alone).
    """
    from dhcvt.ident.coast_down import _coast_ratio
    from dhcvt.ident.speed_channel import flywheel_speed

    t_all = _column(ds, "t_s").astype(float)
    w_all, valid = flywheel_speed(ds, half_window_s=0.01)
    tau_all = ds.data["drive_torque_Nm"].to_numpy(dtype=float)
    out = []
    for seg in find_spin_ups(ds):
        a = int(np.searchsorted(t_all, t_all[seg.start] + trim_s, side="left"))
        b = int(np.searchsorted(t_all, t_all[seg.stop - 1] - trim_s, side="right"))
        keep = np.nonzero(valid[a:b])[0] + a
        if keep.size < 30:
            continue
        r = _coast_ratio(ds, slice(a, b), None)
        match = [c for c in coasts if abs(c.ratio - r) <= ratio_match]
        if not match:
            continue
        alpha = float(np.mean([c.coulomb_decel_rad_per_s2 for c in match]))
        beta = float(np.mean([c.viscous_rate_per_s for c in match]))
        t, w, tau = t_all[keep], np.abs(w_all[keep]), tau_all[keep]
        if envelope is not None:
            t_lim, w_nl = envelope
            tau = np.minimum(tau, t_lim * np.clip(1.0 - w / w_nl, 0.0, 1.0))

        def integral(y: np.ndarray, t: np.ndarray = t) -> np.ndarray:
            return np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))))

        Y = integral(tau)
        G = (w - w[0]) + alpha * (t - t[0]) + beta * integral(w)
        X = np.column_stack([G, np.ones_like(G)])
        coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
        res = Y - X @ coef
        cov = float(res @ res) / max(res.size - 2, 1) * np.linalg.pinv(X.T @ X)
        out.append((float(coef[0]), math.sqrt(max(float(cov[0, 0]), 0.0)), r, float(res @ res), float(Y @ Y)))
    return out


def fit_spin_up_inertia(
    datasets: Sequence[Any],
    coasts: Sequence[CoastDownFit],
    *,
    trim_s: float = 0.03,
    ratio_match: float = 0.02,
) -> InertiaEstimate | None:
    """Inertias from the drill spin-ups of spin-down datasets (see :class:`InertiaEstimate`).

    Parameters
    ----------
    datasets : sequence of ident.dataset.Dataset
        Spin-down datasets (``phase_index`` 2 rows with ``drive_torque_Nm`` > 0, or, without plan
        markers, the drive-on stretches of :func:`dhcvt.ident.segments.find_spin_ups`), with the
        flywheel and load encoders (ω, ω̇ from the smoother) or a flywheel speed channel (the
        integrated equation, :func:`_speed_channel_spin_ups`).
    coasts : sequence of CoastDownFit
        Their coast-down fits (rates α, β per ratio).
    trim_s : float
        Left out at both ends of a spin-up (drill engagement, smoother edges), s.
    ratio_match : float
        A spin-up uses the coasts whose measured ratio is within this of its own.

    Returns
    -------
    InertiaEstimate or None
        None when no dataset has spin-ups with a logged ``drive_torque_Nm`` and coasts at a
        matching ratio. With the drive envelope (``drive_torque_limit_Nm``,
        ``drive_no_load_speed_rad_per_s``) in the rig parameters the logged command is limited by
        it (the simulator's drill); without it the logged torque is taken as the torque applied
        (a measured drive torque, or a current times its torque constant).
    """
    from dhcvt.ident.velocity import smooth_velocity

    J_k, s_k, r_k = [], [], []
    resid2 = tau2 = 0.0
    for ds in datasets:
        params = ds.meta.get("rig", {}).get("parameters") or {}
        w_nl = params.get("drive_no_load_speed_rad_per_s")
        t_lim = params.get("drive_torque_limit_Nm")
        # (torque limit N·m, no-load speed rad/s) of the drive source, when the rig states both
        envelope: tuple[float, float] | None = None
        if (isinstance(w_nl, (int, float)) and w_nl > 0
                and isinstance(t_lim, (int, float)) and t_lim > 0):
            envelope = (float(t_lim), float(w_nl))
        if "drive_torque_Nm" not in ds.data.columns:
            continue
        if not {"flywheel_counts", "load_counts"} <= set(ds.data.columns):
            for j, sj, rj, res2, tq2 in _speed_channel_spin_ups(
                    ds, [c for c in coasts if c.source == str(ds.path)], trim_s, ratio_match,
                    envelope):
                J_k.append(j)
                s_k.append(sj)
                r_k.append(rj)
                resid2 += res2
                tau2 += tq2
            continue
        t = _column(ds, "t_s").astype(float)
        cmd = ds.data["drive_torque_Nm"].to_numpy(dtype=float)
        th_f = _angle(ds, "flywheel")
        th_l = _angle(ds, "load")
        mine = [c for c in coasts if c.source == str(ds.path)]
        for seg in find_spin_ups(ds):
            start, stop = seg.start, seg.stop
            # trimmed in time on the actual stamps (irregular sampling)
            a = int(np.searchsorted(t, t[start] + trim_s, side="left"))
            b = int(np.searchsorted(t, t[stop - 1] - trim_s, side="right"))
            if b - a < 30:
                continue
            r = _ls_ratio(th_f[a:b], th_l[a:b])
            match = [c for c in mine if abs(c.ratio - r) <= ratio_match]
            if not match:
                continue
            alpha = float(np.mean([c.coulomb_decel_rad_per_s2 for c in match]))
            beta = float(np.mean([c.viscous_rate_per_s for c in match]))
            # smoother over the whole spin-up, evaluated inside the trimmed window
            _, w, acc = smooth_velocity(t[start:stop], th_f[start:stop], ds.counts_per_rev("flywheel"),
                                        jerk_psd_rad2_per_s5=1.0e4)
            w, acc = w[a - start:b - start], acc[a - start:b - start]
            # the command of sample k acts over [t_k, t_k+1): compare with the mid-interval state
            w_mid = 0.5 * (w[:-1] + w[1:])
            acc_mid = 0.5 * (acc[:-1] + acc[1:])
            # the drive source's envelope: the command arrives as commanded up to the available
            # torque, which falls linearly from the limit to zero at the no-load speed
            tau = cmd[a:b - 1]
            if envelope is not None:
                limit_Nm, no_load_rad_per_s = envelope
                available = np.clip(1.0 - np.abs(w_mid) / no_load_rad_per_s, 0.0, 1.0)
                tau = np.minimum(tau, limit_Nm * available)
            g = acc_mid + alpha + beta * w_mid
            gg = float(g @ g)
            if gg <= 0:
                continue
            j = float(g @ tau) / gg
            res = tau - j * g
            dof = max(res.size - 1, 1)
            J_k.append(j)
            s_k.append(math.sqrt(float(res @ res) / dof / gg))
            r_k.append(r)
            resid2 += float(res @ res)
            tau2 += float(tau @ tau)
    if not J_k:
        return None
    J = np.array(J_k)
    sJ = np.maximum(np.array(s_k), 1e-9 * np.abs(J))
    r2 = np.array(r_k) ** 2
    separate = float(r2.max() - r2.min()) >= 0.2
    X = np.column_stack([np.ones_like(J), r2]) if separate else np.ones((J.size, 1))
    theta, cov, dof, _ = _wls(X, J, sJ)
    tq = _t95(dof)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    j_in = float(theta[0])
    return InertiaEstimate(
        input_inertia_kg_m2=j_in,
        input_ci95=(j_in - tq * float(sd[0]), j_in + tq * float(sd[0])),
        load_inertia_kg_m2=float(theta[1]) if separate else None,
        load_ci95=(float(theta[1] - tq * sd[1]), float(theta[1] + tq * sd[1])) if separate else None,
        n_spin_ups=int(J.size),
        relative_error=math.sqrt(resid2 / tau2) if tau2 > 0 else float("nan"),
    )


