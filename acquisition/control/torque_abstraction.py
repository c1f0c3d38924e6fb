"""Torque abstraction layer: desired load torque → ratio set-point (report §4.1, eq. 4.2).

Partially inverting the lossless inertia-driven dynamics (eq. 4.1) makes the CVT act on the load
like a torque actuator. For a desired actuation torque τ_ad on the load the ratio must change at::

    ṙ = τ_ad·(r² + I_f/I_l) / (I_f·ω_f)                                   (eq. 4.2)

Derivation check: eq. 4.1 with ω_l = r·ω_f gives I_l·φ̈_l = I_f·ṙ·ω_f/(r² + I_f/I_l), so
τ_ad = I_l·φ̈_l inverts to eq. 4.2.

As in the report (§4.7.1) ṙ passes a rate limiter (the mobile sphere must not move so fast that
the hemispheres slip) and r = ∫ṙ dt is kept inside [ratio_min, ratio_max] (no wind-up: the
integral stops at a bound). The layer is undefined at ω_f = 0 ("the flywheel velocity should
never go to zero, otherwise there will be no actuation torque"), so below
``min_flywheel_speed_rad_per_s`` (default 2 rad/s, ≈19 rpm, about 5 % of the 350 rpm run speed)
it does not actuate: ṙ = 0 and r holds. ω_f comes from a velocity estimate of the flywheel
encoder; its sign is used as measured (ṙ flips with the flywheel direction, as eq. 4.2 says).

Examples
--------
>>> layer = TorqueAbstraction(TorqueAbstractionParams(0.0155, 6.3e-4), dt_s=0.001)
>>> layer.reset(ratio=0.0)
>>> r = layer.step(desired_torque_Nm=0.01, flywheel_velocity_rad_per_s=36.65)
>>> r > 0.0
True
>>> layer.step(desired_torque_Nm=0.01, flywheel_velocity_rad_per_s=0.5) == r  # flywheel stopped
True
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from dhcvt.hysteresis.errors import InvalidParameterError


def ratio_rate_per_s(
    desired_torque_Nm: float,
    ratio: float,
    flywheel_velocity_rad_per_s: float,
    flywheel_inertia_kg_m2: float,
    load_inertia_kg_m2: float,
) -> float:
    """ṙ of eq. 4.2, 1/s: τ_ad·(r² + I_f/I_l)/(I_f·ω_f). Raises for ω_f = 0.

    >>> round(ratio_rate_per_s(2.52e-3, 0.1, 36.65, 0.0155, 6.3e-4), 4)
    0.1092
    """
    if flywheel_velocity_rad_per_s == 0.0:
        raise InvalidParameterError("ratio_rate_per_s: flywheel_velocity_rad_per_s must be non-zero (eq. 4.2)")
    inertia_ratio = flywheel_inertia_kg_m2 / load_inertia_kg_m2
    return desired_torque_Nm * (ratio * ratio + inertia_ratio) / (flywheel_inertia_kg_m2 * flywheel_velocity_rad_per_s)


@dataclass(frozen=True)
class TorqueAbstractionParams:
    """Parameters of the torque abstraction layer.

    Parameters
    ----------
    flywheel_inertia_kg_m2 : float
        I_f, kg·m² (report: 0.0155).
    load_inertia_kg_m2 : float
        I_l, kg·m² (report: 6.3e-4).
    ratio_min, ratio_max : float
        Bounds of the integrated ratio (report: −3.5, 3.5).
    max_ratio_rate_per_s : float
        Rate limit on |ṙ|, 1/s. The report does not print its limiter's value; 2/s crosses the
        full range in 3.5 s, well within the ratio controller's ≈100 rad/s bandwidth, and is 18×
        the ≈0.11/s the report's CPA motion needs.
    min_flywheel_speed_rad_per_s : float
        Below this |ω_f| the layer does not actuate (ṙ = 0), rad/s.
    """

    flywheel_inertia_kg_m2: float
    load_inertia_kg_m2: float
    ratio_min: float = -3.5
    ratio_max: float = 3.5
    max_ratio_rate_per_s: float = 2.0
    min_flywheel_speed_rad_per_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("flywheel_inertia_kg_m2", "load_inertia_kg_m2", "max_ratio_rate_per_s", "min_flywheel_speed_rad_per_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidParameterError(f"TorqueAbstractionParams.{name} must be finite and > 0, got {v!r}")
        if not (math.isfinite(self.ratio_min) and math.isfinite(self.ratio_max) and self.ratio_min < self.ratio_max):
            raise InvalidParameterError(
                "TorqueAbstractionParams: need finite ratio_min < ratio_max, got "
                f"ratio_min={self.ratio_min!r}, ratio_max={self.ratio_max!r}"
            )

    @classmethod
    def from_rig(cls, rig_params: Any, **overrides: Any) -> TorqueAbstractionParams:
        """From an ``acquisition.rig_params.RigParams`` (inertias and ratio range), plus overrides."""
        values = dict(
            flywheel_inertia_kg_m2=float(rig_params.drive_train.flywheel_inertia_kg_m2),
            load_inertia_kg_m2=float(rig_params.drive_train.load_inertia_kg_m2),
            ratio_min=float(rig_params.ratio_min),
            ratio_max=float(rig_params.ratio_max),
        )
        values.update(overrides)
        return cls(**values)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TorqueAbstractionParams:
        return cls(**d)


class TorqueAbstraction:
    """Stateful runner of the abstraction layer: ``step(τ_ad, ω_f) -> r`` each control period.

    The ratio is integrated by forward Euler over ``dt_s`` with the rate-limited ṙ and clamped to
    the ratio range. ``reset(ratio)`` sets the integrator (use the ratio commanded when the layer
    takes over, e.g. 0 at the start of the CPA motion phase).
    """

    def __init__(self, params: TorqueAbstractionParams, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InvalidParameterError(f"TorqueAbstraction: dt_s must be finite and > 0, got {dt_s!r}")
        self.params = params
        self.dt_s = float(dt_s)
        self.reset()

    def reset(self, ratio: float = 0.0) -> None:
        """Set the integrated ratio (clamped to the range) and forget the last rate."""
        p = self.params
        self.ratio = min(max(float(ratio), p.ratio_min), p.ratio_max)
        self.ratio_rate_per_s = 0.0
        self.actuating = False

    def step(self, desired_torque_Nm: float, flywheel_velocity_rad_per_s: float) -> float:
        """Advance one period; return the ratio set-point (dimensionless)."""
        p = self.params
        w = float(flywheel_velocity_rad_per_s)
        tau = float(desired_torque_Nm)
        if not (math.isfinite(w) and math.isfinite(tau)) or abs(w) < p.min_flywheel_speed_rad_per_s:
            self.ratio_rate_per_s = 0.0
            self.actuating = False
            return self.ratio
        rate = ratio_rate_per_s(tau, self.ratio, w, p.flywheel_inertia_kg_m2, p.load_inertia_kg_m2)
        rate = min(max(rate, -p.max_ratio_rate_per_s), p.max_ratio_rate_per_s)
        r = self.ratio + rate * self.dt_s
        r = min(max(r, p.ratio_min), p.ratio_max)
        self.ratio_rate_per_s = (r - self.ratio) / self.dt_s
        self.ratio = r
        self.actuating = True
        return r
