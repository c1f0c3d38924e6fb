"""Kinematics of the DH-CVT: sphere angle ↔ power-split ratio, motor angle ↔ sphere angle.

Ratio of the power-split CVT from the sphere contact angle φ (report eq. 5.1)::

    r_ps(φ) = (−r_fr²·(1 + X) + X·tan φ) / r_fr²

with X the planetary constant and r_fr the fixed-ratio stage. The report does not print X or
r_fr; the defaults come from appendix A.1: X = ring/sun = 28.15/7.925 and r_fr = 30.25/31.413
(crown/spur gear radii). They give r ∈ [−3.53, 3.66] over φ ∈ [15°, 65°] and r = 0 at
φ ≈ 49.9°, where dr/dφ ≈ 9.24 per rad (DESIGN §3).

Nominal reduction from the reconfiguration motor to the sphere frame (appendix A.2): gearbox
1:35, belt pulleys 4.9 mm → 28.22 mm, so sphere angle changes by motor angle / (35·28.22/4.9)
= motor angle / 201.57. The *actual* relation carries the mechanism's hysteresis; this is the
ideal, rigid, backlash-free one that a controller without compensation assumes.

Examples
--------
>>> m = RatioMap()
>>> round(float(m.ratio(m.sphere_angle_rad(0.0))), 12)
0.0
>>> round(float(m.sphere_angle_rad(0.0) * 180 / 3.141592653589793), 2)
49.92
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.hysteresis.errors import InvalidParameterError

PLANETARY_CONSTANT_DEFAULT = 28.15 / 7.925
FIXED_RATIO_DEFAULT = 30.25 / 31.413
MOTOR_TO_SPHERE_REDUCTION_DEFAULT = 35.0 * 28.22 / 4.9


@dataclass(frozen=True)
class RatioMap:
    """Sphere angle ↔ power-split ratio map of report eq. 5.1.

    Parameters
    ----------
    planetary_constant : float
        X, ring over sun radius of the planetary stage (dimensionless, > 0).
    fixed_ratio : float
        r_fr, ratio of the fixed mechanical transmission (dimensionless, > 0).
    """

    planetary_constant: float = PLANETARY_CONSTANT_DEFAULT
    fixed_ratio: float = FIXED_RATIO_DEFAULT

    def __post_init__(self) -> None:
        for name in ("planetary_constant", "fixed_ratio"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InvalidParameterError(f"RatioMap.{name} must be finite and > 0, got {value!r}")

    def ratio(self, sphere_angle_rad: ArrayLike) -> np.ndarray:
        """Power-split ratio r_ps from the sphere angle φ in rad (eq. 5.1)."""
        X, rfr2 = self.planetary_constant, self.fixed_ratio**2
        return (-rfr2 * (1.0 + X) + X * np.tan(np.asarray(sphere_angle_rad, dtype=float))) / rfr2

    def sphere_angle_rad(self, ratio: ArrayLike) -> np.ndarray:
        """Sphere angle φ in rad for a ratio r (inverse of eq. 5.1, φ in (0, π/2))."""
        X, rfr2 = self.planetary_constant, self.fixed_ratio**2
        return np.arctan((np.asarray(ratio, dtype=float) * rfr2 + rfr2 * (1.0 + X)) / X)

    def ratio_slope_per_rad(self, sphere_angle_rad: ArrayLike) -> np.ndarray:
        """dr/dφ = X·sec²φ / r_fr², per rad."""
        c = np.cos(np.asarray(sphere_angle_rad, dtype=float))
        return self.planetary_constant / (c * c * self.fixed_ratio**2)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> RatioMap:
        return cls(**d)


@dataclass(frozen=True)
class MotorToSphere:
    """Ideal (rigid, backlash-free) motor angle ↔ sphere angle relation.

    φ = sphere_angle_at_motor_zero_rad + motor_angle_rad / reduction.

    Parameters
    ----------
    reduction : float
        Motor angle per sphere angle (dimensionless), 35·28.22/4.9 by default (appendix A.2).
    sphere_angle_at_motor_zero_rad : float
        Sphere angle at motor angle 0 (the homing position), rad. Default: φ at r = 0.
    """

    reduction: float = MOTOR_TO_SPHERE_REDUCTION_DEFAULT
    sphere_angle_at_motor_zero_rad: float = float(RatioMap().sphere_angle_rad(0.0))

    def __post_init__(self) -> None:
        if not (np.isfinite(self.reduction) and self.reduction > 0):
            raise InvalidParameterError(
                f"MotorToSphere.reduction must be finite and > 0, got {self.reduction!r}"
            )
        if not (0.0 < self.sphere_angle_at_motor_zero_rad < np.pi / 2):
            raise InvalidParameterError(
                "MotorToSphere.sphere_angle_at_motor_zero_rad must be in (0, π/2) rad, got "
                f"{self.sphere_angle_at_motor_zero_rad!r}"
            )

    def sphere_angle_rad(self, motor_angle_rad: ArrayLike) -> np.ndarray:
        return self.sphere_angle_at_motor_zero_rad + np.asarray(motor_angle_rad, float) / self.reduction

    def motor_angle_rad(self, sphere_angle_rad: ArrayLike) -> np.ndarray:
        return (np.asarray(sphere_angle_rad, float) - self.sphere_angle_at_motor_zero_rad) * self.reduction
