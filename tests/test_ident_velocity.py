"""Velocity estimation from quantised encoder angles (ident.velocity).

The comparison trajectory is this file's own synthetic truth:
ω(t) = 20 + 8·sin(2π·0.7·t) + 3·sin(2π·2.3·t + 0.4) rad/s, 4 s at 1 kHz, read by a 2000
count/rev encoder (report appendix B.2 load encoder) with a random sub-count phase.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import savgol_filter

from dhcvt.ident.encoder import counts_to_angle_rad
from dhcvt.ident.errors import IdentificationError, InvalidParameterError
from dhcvt.ident.velocity import OnlineVelocityEstimator, smooth_velocity

CPR = 2000
DT_S = 1e-3


def _trajectory(rng: np.random.Generator):
    t_s = np.arange(0.0, 4.0, DT_S)
    a1, f1, a2, f2, p2 = 8.0, 0.7, 3.0, 2.3, 0.4
    w = 20 + a1 * np.sin(2 * np.pi * f1 * t_s) + a2 * np.sin(2 * np.pi * f2 * t_s + p2)
    theta = (
        20 * t_s
        - a1 / (2 * np.pi * f1) * (np.cos(2 * np.pi * f1 * t_s) - 1)
        - a2 / (2 * np.pi * f2) * (np.cos(2 * np.pi * f2 * t_s + p2) - math.cos(p2))
    )
    counts = np.floor(theta * CPR / (2 * np.pi) + rng.uniform()).astype(np.int64) % (1 << 16)
    angle = counts_to_angle_rad(counts, CPR, 16)
    return t_s, angle, w


def _rms(e: np.ndarray) -> float:
    inner = e[100:-100]  # leave out the ends, where every estimator has edge effects
    return float(np.sqrt(np.mean(inner * inner)))


def test_rts_beats_finite_differences_and_savitzky_golay(rng):
    t_s, angle, w_true = _trajectory(rng)
    err_fd = _rms(np.gradient(angle, t_s) - w_true)
    err_sg = {
        win: _rms(savgol_filter(angle, win, 3, deriv=1, delta=DT_S) - w_true) for win in (21, 51, 101, 151)
    }
    _, w_rts, _ = smooth_velocity(t_s, angle, CPR)
    err_rts = _rms(w_rts - w_true)
    # Measured (seed 20261213): FD ≈ 0.64, SG(151) ≈ 0.0066, RTS ≈ 0.004 rad/s RMS.
    assert err_rts < err_fd / 50
    assert err_rts < min(err_sg.values())


def test_rts_acceleration_is_sensible(rng):
    t_s, angle, _ = _trajectory(rng)
    _, _, acc = smooth_velocity(t_s, angle, CPR)
    a_true = 8 * 2 * np.pi * 0.7 * np.cos(2 * np.pi * 0.7 * t_s) + 3 * 2 * np.pi * 2.3 * np.cos(
        2 * np.pi * 2.3 * t_s + 0.4
    )
    assert _rms(acc - a_true) < 0.05 * float(np.sqrt(np.mean(a_true**2)))


def test_rts_handles_uneven_sampling(rng):
    t_s, angle, w_true = _trajectory(rng)
    keep = np.sort(rng.choice(t_s.size, size=t_s.size * 3 // 4, replace=False))
    _, w, _ = smooth_velocity(t_s[keep], angle[keep], CPR)
    inner = slice(100, -100)
    assert float(np.sqrt(np.mean((w - w_true[keep])[inner] ** 2))) < 0.02


def _filterpy_rts(t_s, angle, q, r):
    """The smoother as filterpy runs it (batch_filter, then rts_smoother): the test's oracle."""
    from filterpy.kalman import KalmanFilter

    from dhcvt.ident.velocity import constant_acceleration_model

    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.H = np.array([[1.0, 0.0, 0.0]])
    kf.R = np.array([[r]])
    v0 = (angle[5] - angle[0]) / (t_s[5] - t_s[0])
    kf.x = np.array([angle[0], v0, 0.0])
    kf.P = np.diag([r, 1.0e2 + v0 * v0, 1.0e6])
    Fs, Qs = [np.eye(3)], [np.zeros((3, 3))]
    for h in np.diff(t_s):
        F, Q = constant_acceleration_model(float(h), q)
        Fs.append(F)
        Qs.append(Q)
    means, covs, _, _ = kf.batch_filter(angle, Fs=Fs, Qs=Qs)
    xs, _, _, _ = kf.rts_smoother(means, covs, Fs=Fs, Qs=Qs)
    return np.asarray(xs).reshape(angle.size, 3)


@pytest.mark.parametrize("sampling", ["uniform 1 kHz", "irregular (a quarter of the samples dropped)"])
def test_compiled_smoother_equals_filterpy(rng, sampling):
    from dhcvt.ident.velocity import SMOOTH_JERK_PSD_DEFAULT_RAD2_PER_S5 as Q_J

    t_s, angle, _ = _trajectory(rng)
    t_s, angle = t_s[:1500], angle[:1500]
    if sampling.startswith("irregular"):
        keep = np.sort(rng.choice(t_s.size, size=t_s.size * 3 // 4, replace=False))
        t_s, angle = t_s[keep], angle[keep]
    r = (2 * np.pi / CPR) ** 2 / 12
    ref = _filterpy_rts(t_s, angle, Q_J, r)
    got = np.stack(smooth_velocity(t_s, angle, CPR), axis=1)
    for col, name in enumerate(("angle", "velocity", "acceleration")):
        scale = float(np.max(np.abs(ref[:, col])))
        np.testing.assert_allclose(got[:, col], ref[:, col], rtol=0, atol=1e-9 * scale, err_msg=name)


def test_online_estimator_tracks_with_bounded_error(rng):
    t_s, angle, w_true = _trajectory(rng)
    est = OnlineVelocityEstimator(DT_S, CPR)
    est.reset(angle[0])
    w = np.array([est.update(float(a)) for a in angle])
    assert est.velocity_rad_per_s == w[-1]
    # Causal: worse than the smoother, far better than finite differences (measured ≈ 0.07 rad/s).
    assert _rms(w[500:] - w_true[500:]) < 0.15
    assert _rms(w[500:] - w_true[500:]) < _rms(np.gradient(angle, t_s) - w_true) / 4


def test_online_estimator_constant_speed_converges_and_resets():
    est = OnlineVelocityEstimator(DT_S, CPR)
    step = 2 * np.pi / CPR
    for k in range(3000):
        est.update(math.floor(12.0 * k * DT_S / step) * step)
    assert abs(est.velocity_rad_per_s - 12.0) < 0.1
    assert abs(est.acceleration_rad_per_s2) < 5.0
    est.reset(1.5)
    assert (est.angle_rad, est.velocity_rad_per_s, est.acceleration_rad_per_s2) == (1.5, 0.0, 0.0)


def test_online_gain_matches_time_varying_filterpy_limit():
    """The steady-state gain equals the limit of filterpy's time-varying Kalman gain."""
    from filterpy.kalman import KalmanFilter

    from dhcvt.ident.velocity import constant_acceleration_model

    est = OnlineVelocityEstimator(DT_S, CPR)
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.F, kf.Q = constant_acceleration_model(DT_S, est.jerk_psd_rad2_per_s5)
    kf.H = np.array([[1.0, 0.0, 0.0]])
    kf.R = np.array([[(2 * np.pi / CPR) ** 2 / 12]])
    kf.P = np.eye(3)
    for _ in range(5000):
        kf.predict()
        kf.update(0.0)
    np.testing.assert_allclose(est.gain, kf.K.ravel(), rtol=1e-6)


@pytest.mark.parametrize(
    "t_s, angle, exc, match",
    [
        ([0.0, 1.0], [0.0, 1.0], IdentificationError, "at least 3"),
        ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], InvalidParameterError, "strictly increasing"),
        ([0.0, 1.0, 2.0], [0.0, float("nan"), 2.0], InvalidParameterError, "NaN"),
        ([0.0, 1.0, 2.0], [0.0, 1.0], InvalidParameterError, "equal length"),
    ],
)
def test_smooth_velocity_bad_input(t_s, angle, exc, match):
    with pytest.raises(exc, match=match):
        smooth_velocity(t_s, angle, CPR)


def test_online_bad_parameters_named():
    with pytest.raises(InvalidParameterError, match="dt_s"):
        OnlineVelocityEstimator(0.0, CPR)
    with pytest.raises(InvalidParameterError, match="counts_per_rev"):
        OnlineVelocityEstimator(DT_S, -1)
