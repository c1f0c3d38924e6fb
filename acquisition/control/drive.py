"""Input drive: the hand drill that spins the flywheel up (report §5.2, table 5.1).

The drill is modelled as a saturated PI speed controller on the estimated flywheel velocity
that can only push (a drill does not brake)::

    τ_drive = clamp(K·e + (K/T_i)·∫e dt, 0, τ_max),  e = ω_target − ω_f   (ω_target ≥ 0; mirrored)

Removing the drill is ``τ_drive = 0``. K = 0.5 N·m·s/rad gives, with the flywheel's
0.0155 kg·m², a 31 ms time constant; T_i = 0.2 s removes the offset that the input friction
(0.3 N·m on the as-built rig) would leave. 350 rpm (36.65 rad/s) is reached well inside the 6 s
storage phase of table 5.1.

Examples
--------
>>> drill = FlywheelDrive(FlywheelDriveParams(torque_limit_Nm=0.5), dt_s=0.001)
>>> drill.torque_Nm(36.65, 0.0), drill.torque_Nm(36.65, 40.0) < 0.5
(0.5, True)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from dhcvt.hysteresis.errors import InvalidParameterError

#: 350 rpm, the CPA run speed (report §5.2–5.3), rad/s.
CPA_FLYWHEEL_SPEED_RAD_PER_S = 350.0 * 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class FlywheelDriveParams:
    """Tuning of the drill's speed controller (PI, push only).

    Parameters
    ----------
    gain_Nm_s_per_rad : float
        K, N·m per rad/s of speed error (> 0).
    integral_time_s : float
        T_i of the integral action, s (> 0); the integral removes the steady-state error that
        input friction would leave.
    torque_limit_Nm : float
        τ_max, N·m (> 0); use the rig's ``drive_torque_limit_Nm``.
    integration_band_fraction : float
        The integral only runs while |ω_target − ω_f| ≤ this fraction of |ω_target|, so it trims
        the final offset but does not wind up during the spin-up (a push-only drive cannot
        undo an overshoot on a low-friction flywheel).
    """

    gain_Nm_s_per_rad: float = 0.5
    integral_time_s: float = 0.2
    torque_limit_Nm: float = 0.5
    integration_band_fraction: float = 0.05

    def __post_init__(self) -> None:
        for name in ("gain_Nm_s_per_rad", "integral_time_s", "torque_limit_Nm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidParameterError(f"FlywheelDriveParams.{name} must be finite and > 0, got {v!r}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FlywheelDriveParams:
        return cls(**d)


class FlywheelDrive:
    """Saturated, push-only PI speed controller for the drive torque at the flywheel shaft.

    ``torque_Nm(target, ω_f)`` once per control period; ``reset()`` clears the integral (call it
    when the drill is removed and re-attached). The integral is clamped to [0, τ_max] (mirrored
    for a negative target), which also prevents wind-up.
    """

    def __init__(self, params: FlywheelDriveParams | None = None, dt_s: float = 0.001) -> None:
        self.params = FlywheelDriveParams() if params is None else params
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InvalidParameterError(f"FlywheelDrive: dt_s must be finite and > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.reset()

    def reset(self) -> None:
        self._integral_Nm = 0.0

    def torque_Nm(self, target_velocity_rad_per_s: float, flywheel_velocity_rad_per_s: float) -> float:
        """Drive torque in N·m to bring the flywheel towards the target velocity (rad/s)."""
        p = self.params
        target = float(target_velocity_rad_per_s)
        sign = 1.0 if target >= 0 else -1.0
        error = sign * (target - float(flywheel_velocity_rad_per_s))
        gain = p.gain_Nm_s_per_rad
        limit = p.torque_limit_Nm
        integral = self._integral_Nm
        if abs(error) <= p.integration_band_fraction * abs(target):
            integral = integral + gain * error * self.dt_s / p.integral_time_s
        # min(max(x, 0), limit) written out (same result for every x, NaN and -0.0 included)
        integral = 0.0 if 0.0 > integral else integral
        integral = limit if limit < integral else integral
        self._integral_Nm = integral
        u = gain * error + integral
        u = 0.0 if 0.0 > u else u
        u = limit if limit < u else u
        return sign * u
