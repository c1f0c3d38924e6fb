"""The closed-form coast-down of a Coulomb + viscous drive train (report §4.8).

For ω > 0, J·ω̇ = −C − V·ω; with α = C/J and β = V/J::

    ω(t) = ω0·e^{−βt} − α·(1 − e^{−βt})/β
    θ(t) = θ0 + ω0·E1(t) − α·E2(t),    E1 = (1 − e^{−βt})/β,  E2 = (t − E1)/β
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def _e1_e2(t: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """E1 = (1 − e^{−βt})/β and E2 = (t − E1)/β, with their β → 0 limits t and t²/2."""
    t = np.asarray(t, dtype=float)
    x = beta * t
    if abs(beta) * float(np.max(np.abs(t), initial=0.0)) < 1e-4:
        # series: E1 = t(1 − x/2 + x²/6), E2 = t²(1/2 − x/6 + x²/24)
        e1 = t * (1.0 - x / 2.0 + x * x / 6.0)
        e2 = t * t * (0.5 - x / 6.0 + x * x / 24.0)
        return e1, e2
    e1 = -np.expm1(-x) / beta
    e2 = (t - e1) / beta
    return e1, e2


def coast_down_angle_rad(
    t_s: ArrayLike, angle0_rad: float, speed0_rad_per_s: float, coulomb_decel_rad_per_s2: float,
    viscous_rate_per_s: float,
) -> np.ndarray:
    """θ(t) = θ0 + ω0·E1(t) − α·E2(t) of a coast-down with J·ω̇ = −C − V·ω (module docstring).

    Parameters
    ----------
    t_s : array_like
        Time since the start of the coast, s.
    angle0_rad, speed0_rad_per_s : float
        θ0 (rad) and ω0 (rad/s, > 0) at t = 0.
    coulomb_decel_rad_per_s2 : float
        α = C/J, rad/s².
    viscous_rate_per_s : float
        β = V/J, 1/s.

    Returns
    -------
    numpy.ndarray
        Angle, rad (valid while ω(t) > 0).

    Examples
    --------
    >>> round(float(coast_down_angle_rad(2.0, 0.0, 10.0, 1.0, 0.0)), 12)  # 10·2 − 2²/2
    18.0
    """
    e1, e2 = _e1_e2(np.asarray(t_s, dtype=float), float(viscous_rate_per_s))
    return angle0_rad + speed0_rad_per_s * e1 - coulomb_decel_rad_per_s2 * e2
