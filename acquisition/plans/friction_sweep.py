"""``friction-sweep``: constant-velocity sweeps of the reconfiguration motor (its friction).

The motor angle command ramps at constant velocities, in both directions, across the range
between the nominal motor angles of ``ratio_low`` and ``ratio_high``; at constant velocity the
motor torque is friction + gravity residual, and averaging both directions at equal positions
separates the two (Coulomb/viscous/Stribeck fit in ``ident.friction``)::

    init to θ_low → for v in velocities: θ_low → θ_high at +v, dwell, θ_high → θ_low at −v, dwell

Velocities are at the motor shaft (rad/s; 201.6 rad of motor per rad of sphere angle). The
gravity feed-forward is off by default here so that the logged torque is the controller's whole
effort (set ``gravity_feedforward=true`` to keep it). Phases: 0 soft initialisation, 1 sweeps.

Examples
--------
>>> plan = FrictionSweepPlan(velocities_rad_per_s=(10.0,), dwell_s=1.0)
>>> round(plan.duration_s(), 2)
31.44
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from dhcvt.acquisition.control import RatioController
from dhcvt.acquisition.plans.base import (
    ControlledPlan,
    PlanOptions,
    RatioSchedule,
    ScheduleBuilder,
    check_nonnegative,
    check_positive,
    check_ratio,
    smoothstep_array,
)
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.ident.kinematics import MotorToSphere, RatioMap


@dataclass(frozen=True)
class FrictionSweepOptions(PlanOptions):
    """Options of ``friction-sweep``.

    Parameters
    ----------
    velocities_rad_per_s : tuple of float
        Motor-shaft sweep speeds, rad/s (each run up and down).
    ratio_low, ratio_high : float
        Range ends as nominal ratios (dimensionless); the motor angles come from the nominal map.
    gravity_feedforward : bool
        Keep the gravity-residual feed-forward in the logged torque.
    """

    velocities_rad_per_s: tuple[float, ...] = (4.0, 8.0, 16.0, 32.0)
    ratio_low: float = -2.5
    ratio_high: float = 2.5
    init_time_s: float = 5.0
    dwell_s: float = 1.0
    flywheel_speed_rad_per_s: float = 0.0
    gravity_feedforward: bool = False

    def __post_init__(self) -> None:
        if not self.velocities_rad_per_s:
            raise InvalidParameterError("FrictionSweepOptions: velocities_rad_per_s must not be empty")
        for v in self.velocities_rad_per_s:
            check_positive("FrictionSweepOptions", velocities_rad_per_s=v)
        check_ratio("FrictionSweepOptions", ratio_low=self.ratio_low, ratio_high=self.ratio_high)
        check_positive("FrictionSweepOptions", ratio_span=self.ratio_high - self.ratio_low)
        check_nonnegative("FrictionSweepOptions", init_time_s=self.init_time_s, dwell_s=self.dwell_s,
                          flywheel_speed_rad_per_s=self.flywheel_speed_rad_per_s)


class FrictionSweepPlan(ControlledPlan):
    """Constant motor velocities, both directions, across the range."""

    name = "friction-sweep"
    options_class = FrictionSweepOptions
    extra_columns: ClassVar[tuple[str, ...]] = ("motor_velocity_cmd_rad_per_s",)

    def __init__(self, options: FrictionSweepOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self._build(RatioMap(), MotorToSphere())

    def _build(self, ratio_map: RatioMap, motor_to_sphere: MotorToSphere) -> None:
        o = self.options
        self.motor_low_rad = float(motor_to_sphere.motor_angle_rad(ratio_map.sphere_angle_rad(o.ratio_low)))
        self.motor_high_rad = float(motor_to_sphere.motor_angle_rad(ratio_map.sphere_angle_rad(o.ratio_high)))
        b = ScheduleBuilder(o.init_time_s, self.motor_low_rad)
        for v in o.velocities_rad_per_s:
            b.hold(o.dwell_s).ramp_to(self.motor_high_rad, v).hold(o.dwell_s).ramp_to(self.motor_low_rad, v)
        b.hold(o.dwell_s)
        self.schedule: RatioSchedule = b.build()

    def duration_s(self) -> float:
        return self.schedule.end_s

    def make_ratio_controller(self, params: Any) -> RatioController:
        return RatioController.from_rig(params, self.dt_s, gravity_feedforward=self.options.gravity_feedforward)

    def on_start(self) -> None:
        self._build(self.rig_params.ratio_map, self.rig_params.motor_to_sphere)

    def fill_setpoints(self, block: np.ndarray, t_s: np.ndarray) -> None:
        """Soft move from the resting motor angle to the low end, then the velocity schedule."""
        from dhcvt.acquisition.target.blocks import DRIVE_SPEED, MODE_MOTOR_ANGLE

        o = self.options
        block["control_mode"] = MODE_MOTOR_ANGLE
        block["drive_mode"] = DRIVE_SPEED
        block["flywheel_speed_ref_rad_per_s"] = float(o.flywheel_speed_rad_per_s)
        in_init = t_s < o.init_time_s
        block["phase_index"] = np.where(in_init, 0, 1)
        ref = self.schedule.values_at(t_s)
        ref[in_init] = self.motor_low_rad
        block["motor_angle_ref_rad"] = ref
        if o.init_time_s > 0:
            block["ref_blend"] = np.where(in_init, smoothstep_array(t_s / o.init_time_s), 1.0)

    def extra_logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        t_s = setpoints["period"] * self.dt_s
        velocity = self.schedule.slopes_at(t_s)
        velocity[t_s < self.options.init_time_s] = 0.0
        return [velocity]
