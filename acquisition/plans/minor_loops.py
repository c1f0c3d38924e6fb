"""``minor-loops``: minor-loop sweep for Prandtl-Ishlinskii identification.

Around each centre c the desired ratio runs slow triangles of decreasing amplitude (nested minor
loops, the excitation that identifies a PI model's thresholds and weights), followed by
first-order reversal curves (FORCs): from the top c + A₁ down to reversal points spread evenly
over [c − A₁, c + A₁) and back up to the top, each one a minor loop hanging off the major loop.
The flywheel is driven so the experimental ratio can be measured::

    for c in centres:
        ramp to c; for A in amplitudes (decreasing): c → c + A → c − A → c
        if forc_count: ramp to c + A₁; for k in 1..forc_count: down to c + A₁ − 2A₁·k/forc_count,
                       back up to c + A₁
    ramp to 0

Triangles are clipped to [ratio_min, ratio_max]. Phases: 0 soft initialisation, 1 loops.

Examples
--------
>>> plan = MinorLoopsPlan(centres=(0.0,), amplitudes=(1.0, 0.5), forc_count=0, rate_per_s=0.5)
>>> round(plan.duration_s(), 1)
19.0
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
from dhcvt.hysteresis.errors import InvalidParameterError


@dataclass(frozen=True)
class MinorLoopsOptions(PlanOptions):
    """Options of ``minor-loops``.

    Parameters
    ----------
    centres : tuple of float
        Centres of the loops (dimensionless ratios).
    amplitudes : tuple of float
        Triangle half-amplitudes in ratio, run in the order given (decreasing is the classic
        identification input); the first also sets the FORC span.
    forc_count : int
        Number of first-order reversal curves per centre (0: none).
    """

    init_time_s: float = 5.0
    centres: tuple[float, ...] = (0.0, 1.5, -1.5)
    amplitudes: tuple[float, ...] = (1.5, 1.0, 0.6, 0.3, 0.15)
    rate_per_s: float = 0.25
    forc_count: int = 4
    ratio_min: float = -3.5
    ratio_max: float = 3.5
    flywheel_speed_rad_per_s: float = 20.0
    settle_s: float = 2.0

    def __post_init__(self) -> None:
        check_nonnegative("MinorLoopsOptions", init_time_s=self.init_time_s, forc_count=self.forc_count,
                          settle_s=self.settle_s, flywheel_speed_rad_per_s=self.flywheel_speed_rad_per_s)
        check_positive("MinorLoopsOptions", rate_per_s=self.rate_per_s)
        check_ratio("MinorLoopsOptions", centres=self.centres, ratio_min=self.ratio_min, ratio_max=self.ratio_max)
        if not self.centres or not self.amplitudes:
            raise InvalidParameterError("MinorLoopsOptions: centres and amplitudes must not be empty")
        for a in self.amplitudes:
            check_positive("MinorLoopsOptions", amplitudes=a)


class MinorLoopsPlan(ScheduledRatioPlan):
    """Nested triangles of decreasing amplitude and FORCs around chosen centres."""

    name = "minor-loops"
    options_class = MinorLoopsOptions

    def build_schedule(self, t0_s: float) -> RatioSchedule:
        o = self.options
        lo, hi = o.ratio_min, o.ratio_max

        def clip(x: float) -> float:
            return min(max(x, lo), hi)

        b = ScheduleBuilder(t0_s, 0.0)
        for c in o.centres:
            b.ramp_to(c, o.rate_per_s)
            for a in o.amplitudes:
                b.ramp_to(clip(c + a), o.rate_per_s).ramp_to(clip(c - a), o.rate_per_s).ramp_to(c, o.rate_per_s)
            if o.forc_count:
                a1 = o.amplitudes[0]
                top = clip(c + a1)
                b.ramp_to(top, o.rate_per_s)
                for k in range(1, int(o.forc_count) + 1):
                    b.ramp_to(clip(c + a1 - 2.0 * a1 * k / o.forc_count), o.rate_per_s).ramp_to(top, o.rate_per_s)
        b.ramp_to(0.0, o.rate_per_s)
        return b.build()
