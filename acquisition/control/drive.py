"""Input drive: the hand drill that spins the flywheel up (report §5.2, table 5.1).

The drill is modelled as a saturated proportional speed controller on the estimated flywheel
velocity that can only push (a drill does not brake)::

    τ_drive = clamp(K·(ω_target − ω_f), 0, τ_max)      for ω_target ≥ 0 (mirrored for < 0)

Removing the drill is ``τ_drive = 0``. K defaults to 0.05 N·m·s/rad: with the flywheel's
0.0155 kg·m² that is a 0.31 s time constant, so 350 rpm (36.65 rad/s) is reached in a few
seconds with a torque limit of ≈0.5 N·m, inside the 6 s storage phase of table 5.1.

Examples
--------
>>> drill = FlywheelDrive(gain_Nm_s_per_rad=0.05, torque_limit_Nm=0.5)
>>> drill.torque_Nm(36.65, 0.0), drill.torque_Nm(36.65, 40.0)
(0.5, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from hysteresis.errors import InvalidParameterError

#: 350 rpm, the CPA run speed (report §5.2–5.3), rad/s.
CPA_FLYWHEEL_SPEED_RAD_PER_S = 350.0 * 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class FlywheelDrive:
    """Saturated, push-only speed controller for the drive torque at the flywheel shaft.

    Parameters
    ----------
    gain_Nm_s_per_rad : float
        K, N·m per rad/s of speed error (> 0).
    torque_limit_Nm : float
        τ_max, N·m (> 0); use the rig's ``drive_torque_limit_Nm``.
    """

    gain_Nm_s_per_rad: float = 0.05
    torque_limit_Nm: float = 0.5

    def __post_init__(self) -> None:
        for name in ("gain_Nm_s_per_rad", "torque_limit_Nm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidParameterError(f"FlywheelDrive.{name} must be finite and > 0, got {v!r}")

    def torque_Nm(self, target_velocity_rad_per_s: float, flywheel_velocity_rad_per_s: float) -> float:
        """Drive torque in N·m to bring the flywheel towards the target velocity (rad/s)."""
        target = float(target_velocity_rad_per_s)
        u = self.gain_Nm_s_per_rad * (target - float(flywheel_velocity_rad_per_s))
        if target >= 0:
            return min(max(u, 0.0), self.torque_limit_Nm)
        return max(min(u, 0.0), -self.torque_limit_Nm)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FlywheelDrive":
        return cls(**d)
