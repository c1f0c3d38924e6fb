"""``ratio-test``: the ratio controller test of report §5.3 (fig. 5.4).

Soft initialisation to r = 0, then ratio steps and ramps at several rates across the range::

    init (init_time_s) → hold 0 → steps through ``step_ratios`` (each held ``hold_s``)
    → for each rate in ``ramp_rates_per_s``: 0 → ratio_max → ratio_min → 0, hold ``hold_s``

The flywheel is not driven by default (the ratio controller closes its loop on the motor
encoder; set ``flywheel_speed_rad_per_s`` to also record the experimental ratio ω_l/ω_f).
Phases: 0 soft initialisation, 1 steps and ramps.

Examples
--------
>>> plan = RatioTestPlan()
>>> round(plan.duration_s(), 1)
69.0
"""

from __future__ import annotations

from dataclasses import dataclass

from dhcvt.acquisition.plans.base import (
    PlanOptions,
    RatioSchedule,
    ScheduleBuilder,
    ScheduledRatioPlan,
    check_nonnegative,
    check_positive,
    check_ratio,
)


@dataclass(frozen=True)
class RatioTestOptions(PlanOptions):
    """Options of ``ratio-test``.

    Parameters
    ----------
    step_ratios : tuple of float
        Ratios stepped to in turn, each held ``hold_s`` (dimensionless, within ±3.5).
    hold_s : float
        Hold after each step and each ramp cycle, s.
    ramp_rates_per_s : tuple of float
        Ramp rates of the range sweeps, 1/s (ratio per second).
    ramp_ratio_min, ramp_ratio_max : float
        Ends of the ramps (dimensionless).
    """

    init_time_s: float = 2.0
    step_ratios: tuple[float, ...] = (1.0, -1.0, 2.0, -2.0, 0.0)
    hold_s: float = 2.0
    ramp_rates_per_s: tuple[float, ...] = (0.5, 1.0, 2.0)
    ramp_ratio_min: float = -3.5
    ramp_ratio_max: float = 3.5
    flywheel_speed_rad_per_s: float = 0.0

    def __post_init__(self) -> None:
        check_nonnegative("RatioTestOptions", init_time_s=self.init_time_s, hold_s=self.hold_s,
                          flywheel_speed_rad_per_s=self.flywheel_speed_rad_per_s)
        check_ratio("RatioTestOptions", step_ratios=self.step_ratios, ramp_ratio_min=self.ramp_ratio_min,
                    ramp_ratio_max=self.ramp_ratio_max)
        for rate in self.ramp_rates_per_s:
            check_positive("RatioTestOptions", ramp_rates_per_s=rate)


class RatioTestPlan(ScheduledRatioPlan):
    """Ratio steps and ramps (report §5.3, fig. 5.4)."""

    name = "ratio-test"
    options_class = RatioTestOptions

    def build_schedule(self, t0_s: float) -> RatioSchedule:
        o = self.options
        b = ScheduleBuilder(t0_s, 0.0).hold(o.hold_s)
        for r in o.step_ratios:
            b.step_to(r).hold(o.hold_s)
        for rate in o.ramp_rates_per_s:
            b.ramp_to(0.0, rate).ramp_to(o.ramp_ratio_max, rate).ramp_to(o.ramp_ratio_min, rate)
            b.ramp_to(0.0, rate).hold(o.hold_s)
        return b.build()
