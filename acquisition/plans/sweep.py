"""``sweep``: full-range sweep of the reconfiguration (report exp. 2, figs. 5.9–5.10).

The flywheel is kept turning by the input drive (so the experimental ratio ω_l/ω_f can be
measured) while the desired ratio — hence the motor angle, through the nominal map — is swept
slowly over the range and back, ``n_cycles`` times::

    init to 0 → 0 → ratio_max → ratio_min → 0   (at ``rate_per_s``), × n_cycles

Phases: 0 soft initialisation (the flywheel spins up meanwhile), 1 sweep.

Examples
--------
>>> round(SweepPlan().duration_s(), 1)
86.0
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
class SweepOptions(PlanOptions):
    """Options of ``sweep``.

    Parameters
    ----------
    n_cycles : int
        Number of full cycles.
    """

    init_time_s: float = 5.0
    ratio_min: float = -3.5
    ratio_max: float = 3.5
    rate_per_s: float = 0.2
    n_cycles: int = 1
    flywheel_speed_rad_per_s: float = 20.0
    settle_s: float = 11.0

    def __post_init__(self) -> None:
        check_nonnegative("SweepOptions", init_time_s=self.init_time_s, settle_s=self.settle_s,
                          flywheel_speed_rad_per_s=self.flywheel_speed_rad_per_s)
        check_positive("SweepOptions", rate_per_s=self.rate_per_s, n_cycles=self.n_cycles)
        check_ratio("SweepOptions", ratio_min=self.ratio_min, ratio_max=self.ratio_max)
        check_positive("SweepOptions", ratio_span=self.ratio_max - self.ratio_min)


class SweepPlan(ScheduledRatioPlan):
    """Slow full-range ratio sweep with the flywheel driven."""

    name = "sweep"
    options_class = SweepOptions

    def build_schedule(self, t0_s: float) -> RatioSchedule:
        o = self.options
        b = ScheduleBuilder(t0_s, 0.0)
        for _ in range(int(o.n_cycles)):
            b.ramp_to(o.ratio_max, o.rate_per_s).ramp_to(o.ratio_min, o.rate_per_s).ramp_to(0.0, o.rate_per_s)
        return b.build()
