"""Angle → velocity and acceleration with a constant-acceleration Kalman filter.

Model (white-noise jerk, Bar-Shalom et al., *Estimation with Applications to Tracking and
Navigation*, 2001, §6.2; filterpy's ``Q_continuous_white_noise``): the state is
x = [θ, ω, α] (rad, rad/s, rad/s²), sampled every Δt::

        ⎡1  Δt  Δt²/2⎤                ⎡Δt⁵/20  Δt⁴/8  Δt³/6⎤
    F = ⎢0   1   Δt  ⎥ ,   Q = q_j ·  ⎢Δt⁴/8   Δt³/3  Δt²/2⎥ ,   H = [1 0 0],
        ⎣0   0    1  ⎦                ⎣Δt³/6   Δt²/2  Δt   ⎦

with q_j the jerk power spectral density (rad²/s⁵). The encoder's quantisation is the
measurement noise: a uniform error of one count Δ = 2π/counts_per_rev has variance
R = Δ²/12 (Widrow & Kollár, *Quantization Noise*, 2008, ch. 4). The model is input-free
(no drive torque enters), which is also what filterpy 2.0's ``rts_smoother`` assumes: it
ignores any control input.

* :class:`OnlineVelocityEstimator` — causal, for the 1 kHz control loop (the torque abstraction
  layer needs ω_f). At a fixed Δt the Kalman gain converges to a constant; it is computed once at
  construction from the discrete algebraic Riccati equation (``scipy.linalg.solve_discrete_are``,
  with Q from filterpy) and each ``update`` is then a handful of float multiplications — no numpy
  arrays per call, since filterpy's per-call matrix work is far too slow at 1 kHz in Python.
  Using the steady-state gain from the first sample makes the start-up transient slower than the
  time-varying filter's, for a few filter time constants only.
* :func:`smooth_velocity` — offline, the time-varying Kalman filter followed by the
  Rauch-Tung-Striebel smoother (Rauch, Tung & Striebel, AIAA J. 3(8), 1965), the arithmetic of
  filterpy's ``KalmanFilter.batch_filter`` and ``rts_smoother`` compiled
  (:mod:`dhcvt.ident.kalman_rts`; filterpy's Python loop costs about 80 µs a sample): zero lag,
  lower error than finite differences or a Savitzky-Golay derivative on quantised angles.

Examples
--------
>>> import math
>>> est = OnlineVelocityEstimator(dt_s=1e-3, counts_per_rev=2000)
>>> step_rad = 2 * math.pi / 2000
>>> w = [est.update(round(5.0 * k * 1e-3 / step_rad) * step_rad) for k in range(3000)]
>>> abs(sum(w[1000:]) / 2000 - 5.0) < 0.01  # 5 rad/s, quantised to 1.6 counts per sample
True
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.ident.errors import IdentificationError, InvalidParameterError

__all__ = [
    "JERK_PSD_DEFAULT_RAD2_PER_S5",
    "OnlineVelocityEstimator",
    "SMOOTH_JERK_PSD_DEFAULT_RAD2_PER_S5",
    "constant_acceleration_model",
    "smooth_velocity",
]

#: Default jerk power spectral density q_j, rad²/s⁵. With a 2000 count/rev encoder at 1 kHz it
#: puts the causal filter's velocity bandwidth near 20 Hz (the ratio loop's ≈100 rad/s = 16 Hz,
#: DESIGN §4, is tracked) with ≈0.03 rad/s RMS velocity noise at constant speed.
JERK_PSD_DEFAULT_RAD2_PER_S5 = 3.0e3

#: Default q_j of the offline smoother, rad²/s⁵. The smoother has no lag to trade against noise,
#: so a smaller q_j pays: on the comparison trajectory of tests/test_ident_velocity.py
#: (20 ± 11 rad/s, 2000 counts/rev, 1 kHz) q_j = 1e2 gave 0.004 rad/s RMS against 0.011 at 3e3.
SMOOTH_JERK_PSD_DEFAULT_RAD2_PER_S5 = 1.0e2


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"{name} must be a number > 0, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise InvalidParameterError(f"{name} must be finite and > 0, got {value!r}")
    return value


def constant_acceleration_model(
    dt_s: float, jerk_psd_rad2_per_s5: float
) -> tuple[np.ndarray, np.ndarray]:
    """Transition matrix F and process noise Q of the white-jerk model (module docstring).

    Parameters
    ----------
    dt_s : float
        Sample period Δt, s.
    jerk_psd_rad2_per_s5 : float
        Jerk power spectral density q_j, rad²/s⁵.

    Returns
    -------
    F, Q : numpy.ndarray, shape (3, 3)
    """
    from filterpy.common import Q_continuous_white_noise

    F = np.array([[1.0, dt_s, 0.5 * dt_s * dt_s], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    Q = Q_continuous_white_noise(dim=3, dt=dt_s, spectral_density=jerk_psd_rad2_per_s5)
    return F, np.asarray(Q, dtype=float)


def _quantisation_variance_rad2(counts_per_rev: float) -> float:
    step_rad = 2.0 * math.pi / counts_per_rev
    return step_rad * step_rad / 12.0


@functools.lru_cache(maxsize=64)
def _steady_state_gain(dt_s: float, counts_per_rev: float, jerk_psd: float, extra_noise_rad: float) -> tuple[float, float, float]:
    """Steady-state Kalman gain (k_θ, k_ω, k_α) of the online estimator, solved once per tuning."""
    from scipy.linalg import solve_discrete_are

    F, Q = constant_acceleration_model(dt_s, jerk_psd)
    H = np.array([[1.0, 0.0, 0.0]])
    R = np.array([[_quantisation_variance_rad2(counts_per_rev) + extra_noise_rad**2]])
    # Prior (predicted) covariance of the filter in steady state: DARE of the dual system.
    P = solve_discrete_are(F.T, H.T, Q, R)
    K = (P @ H.T) / float((H @ P @ H.T + R)[0, 0])
    return tuple(float(k) for k in K.ravel())  # type: ignore[return-value]


class OnlineVelocityEstimator:
    """Causal steady-state Kalman velocity estimator for the control loop (constant acceleration).

    Parameters
    ----------
    dt_s : float
        Sample period, s (1e-3 for the 1 kHz control loop).
    counts_per_rev : float
        Encoder resolution, counts per revolution; sets R = (2π/counts_per_rev)²/12 rad².
    jerk_psd_rad2_per_s5 : float, keyword-only
        Jerk power spectral density q_j, rad²/s⁵ (default
        :data:`JERK_PSD_DEFAULT_RAD2_PER_S5`). Larger: faster, noisier.
    extra_noise_rad : float, keyword-only
        Standard deviation of measurement noise beyond quantisation, rad (default 0), added in
        quadrature to R.

    Attributes
    ----------
    gain : tuple of float
        Steady-state Kalman gain (k_θ, k_ω, k_α), solved once from the discrete Riccati equation.

    Notes
    -----
    Per call (plain floats)::

        predict:  θ⁻ = θ + Δt·ω + Δt²/2·α,  ω⁻ = ω + Δt·α,  α⁻ = α
        update:   e = z − θ⁻;  θ = θ⁻ + k_θ·e,  ω = ω⁻ + k_ω·e,  α = α⁻ + k_α·e
    """

    def __init__(
        self,
        dt_s: float,
        counts_per_rev: float,
        *,
        jerk_psd_rad2_per_s5: float = JERK_PSD_DEFAULT_RAD2_PER_S5,
        extra_noise_rad: float = 0.0,
    ) -> None:
        self.dt_s = _positive("dt_s", dt_s)
        self.counts_per_rev = _positive("counts_per_rev", counts_per_rev)
        self.jerk_psd_rad2_per_s5 = _positive("jerk_psd_rad2_per_s5", jerk_psd_rad2_per_s5)
        if not (math.isfinite(float(extra_noise_rad)) and float(extra_noise_rad) >= 0):
            raise InvalidParameterError(f"extra_noise_rad must be finite and >= 0, got {extra_noise_rad!r}")
        self.extra_noise_rad = float(extra_noise_rad)
        self.gain: tuple[float, float, float] = _steady_state_gain(
            self.dt_s, self.counts_per_rev, self.jerk_psd_rad2_per_s5, self.extra_noise_rad
        )
        self._half_dt2 = 0.5 * self.dt_s * self.dt_s
        self.reset()

    def reset(self, angle_rad: float = 0.0) -> None:
        """Restart at ``angle_rad`` (rad) with zero velocity and acceleration."""
        self._theta = float(angle_rad)
        self._omega = 0.0
        self._alpha = 0.0

    @property
    def angle_rad(self) -> float:
        """Filtered angle, rad."""
        return self._theta

    @property
    def velocity_rad_per_s(self) -> float:
        """Filtered velocity, rad/s."""
        return self._omega

    @property
    def acceleration_rad_per_s2(self) -> float:
        """Filtered acceleration, rad/s²."""
        return self._alpha

    def update(self, angle_rad: float) -> float:
        """Take one measured angle (rad), return the velocity estimate (rad/s)."""
        dt = self.dt_s
        alpha = self._alpha
        omega_pred = self._omega + dt * alpha
        theta_pred = self._theta + dt * self._omega + self._half_dt2 * alpha
        e = angle_rad - theta_pred
        k0, k1, k2 = self.gain
        self._theta = theta_pred + k0 * e
        self._omega = omega_pred + k1 * e
        self._alpha = alpha + k2 * e
        return self._omega


def smooth_velocity(
    t_s: ArrayLike,
    angle_rad: ArrayLike,
    counts_per_rev: float,
    *,
    jerk_psd_rad2_per_s5: float = SMOOTH_JERK_PSD_DEFAULT_RAD2_PER_S5,
    extra_noise_rad: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offline angle, velocity and acceleration by Kalman filter + RTS smoother.

    Parameters
    ----------
    t_s : array_like, shape (n_samples,)
        Sample times, s, strictly increasing (uneven spacing is allowed: F and Q are built per
        step).
    angle_rad : array_like, shape (n_samples,)
        Measured (quantised) angle, rad, already unwrapped (:func:`ident.encoder.counts_to_angle_rad`).
    counts_per_rev : float
        Encoder resolution; R = (2π/counts_per_rev)²/12 rad².
    jerk_psd_rad2_per_s5 : float, keyword-only
        Jerk power spectral density q_j of the model, rad²/s⁵ (default
        :data:`SMOOTH_JERK_PSD_DEFAULT_RAD2_PER_S5`).
    extra_noise_rad : float, keyword-only
        Extra measurement noise standard deviation, rad, added in quadrature.

    Returns
    -------
    angle_rad, velocity_rad_per_s, acceleration_rad_per_s2 : numpy.ndarray, shape (n_samples,)
        Smoothed estimates.

    Raises
    ------
    IdentificationError
        Fewer than 3 samples.
    InvalidParameterError
        Shapes differ, NaN present, or time not strictly increasing.
    """
    from dhcvt.ident.kalman_rts import kalman_rts_smooth

    t = np.asarray(t_s, dtype=float)
    z = np.asarray(angle_rad, dtype=float)
    if t.ndim != 1 or z.shape != t.shape:
        raise InvalidParameterError(
            f"t_s and angle_rad must be 1-D of equal length, got shapes {t.shape} and {z.shape}"
        )
    if t.size < 3:
        raise IdentificationError(f"smooth_velocity needs at least 3 samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(z))):
        raise InvalidParameterError("t_s or angle_rad contains NaN or infinite values")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InvalidParameterError(f"t_s must be strictly increasing; t_s[{k + 1}] <= t_s[{k}]")
    cpr = _positive("counts_per_rev", counts_per_rev)
    q = _positive("jerk_psd_rad2_per_s5", jerk_psd_rad2_per_s5)
    r = _quantisation_variance_rad2(cpr) + float(extra_noise_rad) ** 2

    # Start from the first samples; generous uncertainty lets the smoother settle the ends.
    v0 = (z[min(5, z.size - 1)] - z[0]) / (t[min(5, z.size - 1)] - t[0])
    x0 = np.array([z[0], v0, 0.0])
    P0 = np.diag([r, 1.0e2 + v0 * v0, 1.0e6])
    # Step k predicts from sample k-1 to k; the first step has zero length (an update only).
    steps = np.concatenate(([0.0], dt))
    xs = kalman_rts_smooth(z, steps, q, r, x0, P0)
    return xs[:, 0].copy(), xs[:, 1].copy(), xs[:, 2].copy()
