"""Input and output friction from coast-downs (report §4.8, §6.2 "decoupled friction models for
input and output").

In a coast-down the drill is off and the flywheel decelerates under friction. In the rigid limit
of the drive train (DESIGN §3), at a ratio r held fixed (load speed r·ω_f)::

    (J_in + r²·J_load)·ω̇_f = −T_in(ω_f) − r·T_out(r·ω_f)

with J_load the inertia turning at the load speed (load disc + fixed hemisphere). With
Coulomb + viscous laws T(ω) = F_c·sign(ω) + F_v·ω on each side this is, for ω_f > 0,
J·ω̇ = −C − V·ω with C = F_c,in + |r|·F_c,out and V = F_v,in + r²·F_v,out, whose solution
(α = C/J, β = V/J) is the closed-form coast-down of :mod:`dhcvt.ident.coast_down_model`::

    ω(t) = ω0·e^{−βt} − α·(1 − e^{−βt})/β
    θ(t) = θ0 + ω0·E1(t) − α·E2(t),    E1 = (1 − e^{−βt})/β,  E2 = (t − E1)/β

:func:`fit_coast_down` fits it to the *angle* record (unwrapped encoder counts): the residual is
the quantisation error itself (≈ Δ²/12 variance), nothing is differentiated. For a given β the
model is linear in (θ0, ω0, α), so β is found by a bounded 1-D search of the least-squares
residual (variable projection, Golub & Pereyra 1973). Only the part of each coast above
``min_speed_rad_per_s`` is used (2 rad/s by default, the plans' ratio-measurement threshold;
above the Stribeck region of the simulator, v_s = 0.5 rad/s, and of typical bearings).

Each coast k gives C_k = J_k·α_k and V_k = J_k·β_k, with J_k = J_in + r_k²·J_load from the
rig parameters recorded in the dataset (``meta['rig']['parameters']['drive_train']``) and r_k
the ratio *measured* from the two encoders over the coast, r_k ≈ Δθ_load/Δθ_flywheel (never the
commanded ratio: the hysteresis of the mechanism leaves the rig elsewhere, report §5.3; taken
as the least-squares slope of θ_load against θ_flywheel over the fitted window). Then
weighted least squares over the coasts: C_k = F_c,in + |r_k|·F_c,out, V_k = F_v,in +
r_k²·F_v,out. Output friction needs coasts at two or more different |r|.

This module never reads a ``truth_`` column.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from typing import Any, TypedDict

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.datasets.rig_description import require_rig_value
from dhcvt.ident._fit_support import _angle, _column, _t95, _wls
from dhcvt.ident.coast_down_model import _e1_e2, coast_down_angle_rad
from dhcvt.ident.errors import DatasetError, IdentificationError, InvalidParameterError
from dhcvt.ident.friction_result import CoastDownFit, FrictionEstimate, FrictionFitWarning

#: Lowest flywheel speed used in a coast-down fit, rad/s (see module docstring).
MIN_SPEED_DEFAULT_RAD_PER_S = 2.0
#: Coasts whose measured |r| is below this count as "ratio zero" (dimensionless).
ZERO_RATIO_TOLERANCE = 0.05
#: Coasts whose slowest speed is above this fraction of the fastest cannot separate Coulomb from
#: viscous friction reliably (the curvature of ω(t) carries the split): a warning says so.
NARROW_SPEED_SPAN_FRACTION = 0.5
#: Half window of the measured deceleration of an encoder coast (the fit-quality metric), s.
ACCEL_HALF_WINDOW_ENCODER_S = 0.05
#: ``phase_index`` of the coast in the ``spin-down`` plan.
SPIN_DOWN_COAST_PHASE = 3


# --------------------------------------------------------------------------------------------
# Coast-down model and fit
# --------------------------------------------------------------------------------------------


def _linear_part(tau: np.ndarray, theta: np.ndarray, beta: float) -> tuple[np.ndarray, float]:
    e1, e2 = _e1_e2(tau, beta)
    A = np.column_stack([np.ones_like(tau), e1, -e2])
    coef, *_ = np.linalg.lstsq(A, theta, rcond=None)
    r = theta - A @ coef
    return coef, float(r @ r)


class _CoastLabels(TypedDict):
    """The keyword arguments :func:`fit_coast_down` and :func:`fit_coast_down_speed` share."""

    inertia_kg_m2: float | None
    ratio: float
    run_index: int
    source: str


def _coast_record(t_s: ArrayLike, values: ArrayLike, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``t_s`` and the measured ``values`` (named ``name`` in errors) as float arrays, checked: 1-D of
    equal length, at least 20 samples, finite, time strictly increasing."""
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.ndim != 1 or v.shape != t.shape:
        raise InvalidParameterError(f"t_s and {name} must be 1-D of equal length, got {t.shape} and {v.shape}")
    if t.size < 20:
        raise IdentificationError(f"a coast-down fit needs at least 20 samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise InvalidParameterError(f"t_s or {name} contains NaN or infinite values")
    if np.any(np.diff(t) <= 0):
        raise InvalidParameterError("t_s must be strictly increasing")
    return t, v

def fit_coast_down(
    t_s: ArrayLike,
    angle_rad: ArrayLike,
    *,
    inertia_kg_m2: float | None = None,
    ratio: float = float("nan"),
    run_index: int = -1,
    source: str = "",
) -> CoastDownFit:
    """Fit the closed-form coast-down θ(t) = θ0 + ω0·E1 − α·E2 to an angle record.

    Parameters
    ----------
    t_s : array_like, shape (n_samples,)
        Sample times, s, strictly increasing.
    angle_rad : array_like, shape (n_samples,)
        Unwrapped, quantised flywheel angle, rad; the flywheel must not stop or reverse inside the
        window (cut the record above the Stribeck region first).
    inertia_kg_m2 : float or None
        Effective inertia, to express α and β as torques (C = J·α, V = J·β).
    ratio, run_index, source
        Stored in the result.

    Returns
    -------
    CoastDownFit

    Raises
    ------
    IdentificationError
        Fewer than 20 samples or no net motion.
    InvalidParameterError
        Bad shapes, NaN, time not increasing.

    Warns
    -----
    FrictionFitWarning
        β at its search bound, or a clearly negative α (the record is no free coast-down).
    """
    from scipy.optimize import minimize_scalar

    t, th = _coast_record(t_s, angle_rad, "angle_rad")
    direction = 1 if th[-1] >= th[0] else -1
    if th[-1] == th[0]:
        raise IdentificationError("the flywheel angle does not change over the coast-down window")
    y = direction * th
    tau = t - t[0]
    duration = float(tau[-1])
    # Search β on a log grid, then refine; β = 0 is tried too (pure Coulomb).
    beta_max = 50.0 / duration
    grid = np.concatenate(([0.0], np.geomspace(1e-4 / duration, beta_max, 60)))
    rss = np.array([_linear_part(tau, y, b)[1] for b in grid])
    k = int(np.argmin(rss))
    lo = grid[max(k - 1, 0)]
    hi = grid[min(k + 1, grid.size - 1)]
    beta = float(grid[k])
    if hi > lo:
        res = minimize_scalar(lambda b: _linear_part(tau, y, b)[1], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-9 * max(hi, 1.0)})
        if res.fun <= rss[k]:
            beta = float(res.x)
    coef, rss_opt = _linear_part(tau, y, beta)
    theta0, omega0, alpha = (float(c) for c in coef)
    if beta >= 0.99 * beta_max:
        warnings.warn(
            f"coast-down fit {source or ''} ran into its bound on the viscous rate (β = {beta:.3g} 1/s, "
            f"bound 50/duration): the record does not look like a coast-down",
            FrictionFitWarning,
            stacklevel=2,
        )
    if alpha < 0 and alpha * duration < -0.01 * abs(omega0):
        warnings.warn(
            f"coast-down fit {source or ''} found a negative Coulomb deceleration (α = {alpha:.3g} rad/s²): "
            "is a drive torque still acting in the window?",
            FrictionFitWarning,
            stacklevel=2,
        )
    # Covariance of (θ0, ω0, α, β) from the Jacobian; ∂θ/∂β by central difference.
    e1, e2 = _e1_e2(tau, beta)
    h = max(1e-6, 1e-4 * beta)
    b_lo = max(beta - h, 0.0)
    b_hi = beta + h
    th_hi = coast_down_angle_rad(tau, theta0, omega0, alpha, b_hi)
    th_lo = coast_down_angle_rad(tau, theta0, omega0, alpha, b_lo)
    dtheta_dbeta = (th_hi - th_lo) / (b_hi - b_lo)
    J = np.column_stack([np.ones_like(tau), e1, -e2, dtheta_dbeta])
    dof = max(tau.size - 4, 1)
    s2 = rss_opt / dof
    cov4 = s2 * np.linalg.pinv(J.T @ J)
    cov = ((float(cov4[2, 2]), float(cov4[2, 3])), (float(cov4[3, 2]), float(cov4[3, 3])))
    w_end = omega0 * math.exp(-beta * duration) - alpha * float(e1[-1])
    return CoastDownFit(
        coulomb_decel_rad_per_s2=alpha,
        viscous_rate_per_s=beta,
        covariance=cov,
        speed_start_rad_per_s=omega0,
        speed_end_rad_per_s=float(w_end),
        angle_start_rad=theta0,
        t_start_s=float(t[0]),
        t_end_s=float(t[-1]),
        n_samples=int(t.size),
        residual_rms_rad=math.sqrt(rss_opt / tau.size),
        direction=direction,
        ratio=float(ratio),
        inertia_kg_m2=None if inertia_kg_m2 is None else float(inertia_kg_m2),
        run_index=int(run_index),
        source=str(source),
    )


# --------------------------------------------------------------------------------------------
# Datasets → coast-downs → input/output friction
# --------------------------------------------------------------------------------------------




def fit_coast_down_speed(
    t_s: ArrayLike,
    speed_rad_per_s: ArrayLike,
    *,
    inertia_kg_m2: float | None = None,
    ratio: float = float("nan"),
    run_index: int = -1,
    source: str = "",
) -> CoastDownFit:
    """Fit the closed-form coast-down ω(t) = ω0·e^{−βt} − α·E1(t) to a measured speed.

    For a log with a speed channel (tachometer, hall sensor) instead of an encoder: the same
    model as :func:`fit_coast_down` (module docstring), fitted to ω on the actual time stamps.
    For a given β it is linear in (ω0, α); β by the same bounded 1-D search (variable
    projection). Leave dropouts out first (:func:`dhcvt.ident.speed_channel.speed_dropouts`).

    Parameters
    ----------
    t_s : array_like, shape (n_samples,)
        Sample times, s, strictly increasing (irregular spacing is fine).
    speed_rad_per_s : array_like, shape (n_samples,)
        Measured flywheel speed, rad/s, of one sign over the window.
    inertia_kg_m2, ratio, run_index, source
        As in :func:`fit_coast_down`.

    Returns
    -------
    CoastDownFit
        ``measured`` is ``'speed'``; ``residual_rms_rad_per_s`` the speed residual.

    Raises
    ------
    IdentificationError
        Fewer than 20 samples or a speed that changes sign.
    InvalidParameterError
        Bad shapes, NaN, time not increasing.
    """
    from scipy.optimize import minimize_scalar

    t, w = _coast_record(t_s, speed_rad_per_s, "speed_rad_per_s")
    direction = 1 if float(np.median(w)) >= 0 else -1
    y = direction * w
    if np.any(y <= 0):
        raise IdentificationError("the flywheel speed changes sign or stops inside the coast-down window")
    tau = t - t[0]
    duration = float(tau[-1])

    def linear(beta: float) -> tuple[np.ndarray, float]:
        e1, _ = _e1_e2(tau, beta)
        A = np.column_stack([np.exp(-beta * tau), -e1])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = y - A @ coef
        return coef, float(r @ r)

    beta_max = 50.0 / duration
    grid = np.concatenate(([0.0], np.geomspace(1e-4 / duration, beta_max, 60)))
    rss = np.array([linear(b)[1] for b in grid])
    k = int(np.argmin(rss))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    beta = float(grid[k])
    if hi > lo:
        res = minimize_scalar(lambda b: linear(b)[1], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-9 * max(hi, 1.0)})
        if res.fun <= rss[k]:
            beta = float(res.x)
    coef, rss_opt = linear(beta)
    omega0, alpha = float(coef[0]), float(coef[1])
    if beta >= 0.99 * beta_max:
        warnings.warn(
            f"coast-down fit {source or ''} ran into its bound on the viscous rate (β = {beta:.3g} 1/s, "
            "bound 50/duration): the record does not look like a coast-down",
            FrictionFitWarning,
            stacklevel=2,
        )
    if beta == 0.0:
        warnings.warn(
            f"coast-down fit {source or ''} put the viscous rate at its bound 0: the deceleration does not grow "
            "with the speed over this coast (a Coulomb + viscous law with F_v >= 0 cannot follow it)",
            FrictionFitWarning,
            stacklevel=2,
        )
    e1, _ = _e1_e2(tau, beta)
    h = max(1e-6, 1e-4 * beta)
    b_lo, b_hi = max(beta - h, 0.0), beta + h

    def model(b: float) -> np.ndarray:
        return omega0 * np.exp(-b * tau) - alpha * _e1_e2(tau, b)[0]

    J = np.column_stack([np.exp(-beta * tau), -e1, (model(b_hi) - model(b_lo)) / (b_hi - b_lo)])
    s2 = rss_opt / max(tau.size - 3, 1)
    cov3 = s2 * np.linalg.pinv(J.T @ J)
    cov = ((float(cov3[1, 1]), float(cov3[1, 2])), (float(cov3[2, 1]), float(cov3[2, 2])))
    return CoastDownFit(
        coulomb_decel_rad_per_s2=alpha,
        viscous_rate_per_s=beta,
        covariance=cov,
        speed_start_rad_per_s=omega0,
        speed_end_rad_per_s=float(model(beta)[-1]),
        angle_start_rad=0.0,
        t_start_s=float(t[0]),
        t_end_s=float(t[-1]),
        n_samples=int(t.size),
        residual_rms_rad=float("nan"),
        direction=direction,
        ratio=float(ratio),
        inertia_kg_m2=None if inertia_kg_m2 is None else float(inertia_kg_m2),
        run_index=int(run_index),
        source=str(source),
        measured="speed",
        residual_rms_rad_per_s=math.sqrt(rss_opt / tau.size),
    )


def deceleration_rms_fraction(
    fit: CoastDownFit, t_s: np.ndarray, speed_rad_per_s: np.ndarray, half_window_s: float
) -> float:
    """How well the fitted torque reproduces the measured deceleration over a coast.

    RMS of J·(−ω̇) − (C + V·ω) over the coast as a fraction of the mean of J·(−ω̇), with ω̇
    the least-squares slope of the measured speed over ±``half_window_s`` on the actual time
    stamps (:func:`dhcvt.ident.speed_channel.window_slope`). J cancels: the fraction is the same
    whichever inertia scales the torques (and is defined without one).
    """
    from dhcvt.ident.speed_channel import window_slope

    w = fit.direction * np.asarray(speed_rad_per_s, dtype=float)
    decel = -window_slope(np.asarray(t_s, dtype=float), w, half_window_s)
    model = fit.coulomb_decel_rad_per_s2 + fit.viscous_rate_per_s * w
    ok = np.isfinite(decel)
    mean = float(np.mean(decel[ok])) if ok.any() else float("nan")
    return float(np.sqrt(np.mean((decel[ok] - model[ok]) ** 2)) / mean) if ok.any() and mean > 0 else float("nan")


def _coast_ratio(ds: Any, sl: slice, th_f: np.ndarray | None) -> float:
    """Measured ratio over a coast window: θ_load against θ_flywheel, a logged ratio, or 0.

    The least-squares slope of θ_load against θ_flywheel uses every sample, so single-count
    quantisation at the ends averages out. A log with neither the two encoders nor a
    ``ratio_measured`` column has no load side measured: the coast is the input alone (r = 0).
    """
    if th_f is not None and "load_counts" in ds.data.columns:
        th_l = _angle(ds, "load")
        x = th_f[sl] - th_f[sl].mean()
        sxx = float(x @ x)
        return float(x @ (th_l[sl] - th_l[sl].mean()) / sxx) if sxx > 0 else float("nan")
    if "ratio_measured" in ds.data.columns:
        return float(np.mean(ds.data["ratio_measured"].to_numpy(dtype=float)[sl]))
    return 0.0


def coast_downs_of_dataset(
    ds: Any,
    *,
    min_speed_rad_per_s: float = MIN_SPEED_DEFAULT_RAD_PER_S,
    settle_s: float = 0.02,
) -> list[CoastDownFit]:
    """Fit every coast of a ``spin-down`` dataset.

    The coasts are the plan's (rows with ``phase_index`` = 3) or, in a log without plan markers,
    those found from the signals (drive torque off, flywheel decelerating:
    :func:`dhcvt.ident.segments.find_coasts`; never across a time gap between runs).

    Parameters
    ----------
    ds : dhcvt.datasets.dataset.Dataset
        A spin-down dataset: ``t_s`` and the flywheel as ``flywheel_counts`` (fitted on the
        angle, :func:`fit_coast_down`) or as a speed channel ``flywheel_velocity_rad_per_s``
        (fitted on the speed without its dropouts, :func:`fit_coast_down_speed`); the ratio from
        ``load_counts`` or ``ratio_measured`` (without either the coast is the input alone);
        ``phase_index`` or ``drive_torque_Nm`` if logged; ``run_index`` if present. Rig keys
        ``drive_train.flywheel_inertia_kg_m2`` (and ``load_inertia_kg_m2`` for coasts at r ≠ 0)
        from ``meta.json`` or :func:`dhcvt.datasets.rig_description.apply_rig_description`:
        without the flywheel inertia the fits carry no inertia and give only the rates
        α = F_c/J and β = F_v/J.
    min_speed_rad_per_s : float
        Only the part of a coast above this flywheel speed is fitted, rad/s.
    settle_s : float
        Skipped at the start of each coast (drill release, spring-damper transients), s.

    Returns
    -------
    list of CoastDownFit
        With the measured ratio, the effective inertia J_in + r²·J_load (or None) and the RMS
        of the deceleration torque residual as a fraction of its mean.
    """
    from dhcvt.ident.segments import SPEED_CHANNEL_ACCEL_HALF_WINDOW_S, find_coasts
    from dhcvt.ident.speed_channel import flywheel_speed, has_flywheel_encoder

    t = _column(ds, "t_s").astype(float)
    runs = ds.data["run_index"].to_numpy() if "run_index" in ds.data.columns else np.full(t.size, -1)
    encoder = has_flywheel_encoder(ds)
    th_f = _angle(ds, "flywheel") if encoder else None
    speed, valid = flywheel_speed(ds, half_window_s=0.01)
    decel_window_s = ACCEL_HALF_WINDOW_ENCODER_S if encoder else SPEED_CHANNEL_ACCEL_HALF_WINDOW_S
    segments = find_coasts(ds, min_speed_rad_per_s=min_speed_rad_per_s)
    windows = []
    for seg in segments:
        start = int(np.searchsorted(t, t[seg.start] + settle_s, side="left"))
        stop = seg.stop
        if stop - start < 20:
            continue
        fast = np.abs(speed[start:stop]) >= min_speed_rad_per_s
        if not fast[0]:
            continue
        end = start + (int(np.argmin(fast)) if not fast.all() else fast.size)
        if end - start < 20:
            continue
        sl = slice(start, end)
        windows.append((sl, _coast_ratio(ds, sl, th_f)))
    if not windows:
        return []
    # The inertias are needed only now, and J_load only for coasts away from ratio zero. Without
    # the flywheel inertia the fits keep the rates α = F_c/J, β = F_v/J only.
    try:
        j_in: float | None = require_rig_value(
            ds, "drive_train.flywheel_inertia_kg_m2", "coast-down rates → input friction torques")
    except DatasetError:
        j_in = None
    j_load = 0.0
    if j_in is not None:
        try:
            j_load = require_rig_value(ds, "drive_train.load_inertia_kg_m2")
        except DatasetError:
            if any(abs(r) >= ZERO_RATIO_TOLERANCE for _, r in windows):
                raise
        try:
            j_load += require_rig_value(ds, "drive_train.fixed_hemisphere_inertia_kg_m2")
        except DatasetError:
            pass
    fits: list[CoastDownFit] = []
    for sl, ratio in windows:
        j_eff = None if j_in is None else j_in + ratio * ratio * j_load
        common: _CoastLabels = {"inertia_kg_m2": j_eff, "ratio": ratio,
                                "run_index": int(runs[sl.start]), "source": str(ds.path)}
        if th_f is not None:
            fit = fit_coast_down(t[sl], th_f[sl], **common)
        else:
            ok = valid[sl]
            fit = fit_coast_down_speed(t[sl][ok], speed[sl][ok], **common)
        fraction = deceleration_rms_fraction(fit, t[sl][valid[sl]], speed[sl][valid[sl]], decel_window_s)
        fits.append(dataclasses.replace(fit, deceleration_rms_fraction=fraction))
    return fits


#: ``phase_index`` of the spin-up in the ``spin-down`` plan.


def fit_spin_downs(
    coasts: Sequence[CoastDownFit],
) -> tuple[FrictionEstimate, FrictionEstimate | None]:
    """Input (and, with two or more |r| levels, output) friction from fitted coast-downs.

    WLS of C_k = F_c,in + |r_k|·F_c,out and V_k = F_v,in + r_k²·F_v,out over the coasts
    (module docstring). Coasts with |r| < :data:`ZERO_RATIO_TOLERANCE` only inform the input.

    Returns
    -------
    (input, output)
        ``output`` is None when the measured ratios do not spread enough (a
        :class:`FrictionFitWarning` says so).
    """
    usable = [c for c in coasts if c.inertia_kg_m2 is not None and math.isfinite(c.ratio)]
    if not usable:
        raise IdentificationError("no coast-down with a measured ratio and an inertia to fit friction from")
    r = np.array([abs(c.ratio) for c in usable])
    J = np.array([c.inertia_kg_m2 for c in usable], dtype=float)
    C = J * np.array([c.coulomb_decel_rad_per_s2 for c in usable])
    V = J * np.array([c.viscous_rate_per_s for c in usable])
    sC = J * np.sqrt([max(c.covariance[0][0], 0.0) for c in usable])
    sV = J * np.sqrt([max(c.covariance[1][1], 0.0) for c in usable])
    # Floors so a perfectly quantised coast does not dominate: 1e-6 of the value.
    sC = np.maximum(sC, 1e-6 * np.abs(C) + 1e-15)
    sV = np.maximum(sV, 1e-6 * np.abs(V) + 1e-15)
    w_hi = max(abs(c.speed_start_rad_per_s) for c in usable)
    w_lo = min(abs(c.speed_end_rad_per_s) for c in usable)
    if w_lo > NARROW_SPEED_SPAN_FRACTION * w_hi:
        warnings.warn(
            f"the coast-downs only span {w_lo:.3g}…{w_hi:.3g} rad/s: Coulomb and viscous friction are "
            "nearly collinear there, so their split (and its interval) is unreliable; the total drag "
            "at those speeds is well determined. Let the flywheel coast further (spin-down option "
            "'coast_timeout_s') or start coasts at lower speeds",
            FrictionFitWarning,
            stacklevel=2,
        )
    levels = np.unique(np.round(r, 2))
    separate = levels.size >= 2 and float(r.max() - r.min()) >= 0.2
    if not separate and float(r.min()) >= ZERO_RATIO_TOLERANCE:
        raise IdentificationError(
            f"all coast-downs ran at |r| ≈ {float(r.mean()):.3g}: input and output friction cannot be "
            "separated; add coasts at ratio 0 or at other ratios (spin-down option 'ratios')"
        )
    if separate:
        XC = np.column_stack([np.ones_like(r), r])
        XV = np.column_stack([np.ones_like(r), r * r])
    else:
        keep = r < ZERO_RATIO_TOLERANCE
        r, C, V, sC, sV = r[keep], C[keep], V[keep], sC[keep], sV[keep]
        XC = XV = np.ones((r.size, 1))
        warnings.warn(
            "spin-downs at one |ratio| level only: output friction not identified (add coasts at "
            "fixed non-zero ratios)",
            FrictionFitWarning,
            stacklevel=2,
        )
    thC, covC, dofC, rmsC = _wls(XC, C, sC)
    thV, covV, dofV, rmsV = _wls(XV, V, sV)
    tC, tV = _t95(dofC), _t95(dofV)

    def estimate(i: int, shaft: str, method: str) -> FrictionEstimate:
        c, v = float(thC[i]), float(thV[i])
        sc, sv = math.sqrt(max(covC[i, i], 0.0)), math.sqrt(max(covV[i, i], 0.0))
        return FrictionEstimate(
            shaft=shaft,
            coulomb_torque_Nm=c,
            viscous_Nm_s_per_rad=v,
            coulomb_ci95=(c - tC * sc, c + tC * sc),
            viscous_ci95=(v - tV * sv, v + tV * sv),
            coulomb_std=sc,
            viscous_std=sv,
            n_points=int(r.size),
            residual_rms_Nm=rmsC,
            method=method,
        )

    inp = estimate(0, "flywheel", "coast-down closed-form fit on the flywheel angle; WLS over coasts")
    out = estimate(1, "load", "coast-downs at several measured ratios, C = F_c,in + |r|·F_c,out") if separate else None
    return inp, out


# --------------------------------------------------------------------------------------------
# Friction sweeps → reconfiguration friction
# --------------------------------------------------------------------------------------------


