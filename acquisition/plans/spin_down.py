"""``spin-down``: flywheel coast-down tests (input friction, report §4.8, §5.3).

For each fixed ratio in ``ratios`` (zero ratio only, by default) and each speed in
``speeds_rad_per_s``: the drill spins the flywheel up to the speed, is removed, and the flywheel
coasts down until it is nearly stopped (or ``coast_timeout_s``). At r = 0 only the input side
turns; runs at fixed non-zero ratios add the load side, which separates input and output
friction ((J_in + r²J_load)·ω̇_f = −T_in(ω_f) − r·T_out(r·ω_f)).

Phases: 0 soft initialisation, 1 ratio change and settle, 2 spin-up, 3 coast, 4 rest.
``run_index`` counts the spin-downs from 0.

Examples
--------
>>> plan = SpinDownPlan(speeds_rad_per_s=(20.0,), coast_timeout_s=10.0)
>>> plan.duration_s()
28.5
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from dhcvt.acquisition.control import CPA_FLYWHEEL_SPEED_RAD_PER_S
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.acquisition.plans.base import (
    ControlDecision,
    ControlledPlan,
    PlanOptions,
    check_nonnegative,
    check_positive,
    check_ratio,
)


@dataclass(frozen=True)
class SpinDownOptions(PlanOptions):
    """Options of ``spin-down``.

    Parameters
    ----------
    speeds_rad_per_s : tuple of float
        Start speeds of the coast-downs, rad/s (default: 350 rpm = 36.65, 25, 15).
    ratios : tuple of float
        Fixed desired ratios, one block of spin-downs each (default: (0.0,)).
    ratio_rate_per_s : float
        Ramp rate between the ratios, ratio per second.
    ratio_settle_s : float
        Hold after reaching a ratio before spinning up, s.
    spin_up_timeout_s : float
        Longest spin-up, s.
    speed_tolerance_fraction : float
        Spin-up is done when ω_f ≥ (1 − this)·target for ``speed_hold_s`` (dimensionless).
    speed_hold_s : float
        See above, s.
    stop_speed_rad_per_s : float
        A coast ends when |ω_f| falls below this, rad/s.
    coast_timeout_s : float
        Longest coast, s.
    rest_s : float
        Pause after each coast, s.
    """

    speeds_rad_per_s: tuple[float, ...] = (CPA_FLYWHEEL_SPEED_RAD_PER_S, 25.0, 15.0)
    ratios: tuple[float, ...] = (0.0,)
    init_time_s: float = 2.0
    ratio_rate_per_s: float = 1.0
    ratio_settle_s: float = 1.0
    spin_up_timeout_s: float = 15.0
    speed_tolerance_fraction: float = 0.02
    speed_hold_s: float = 0.3
    stop_speed_rad_per_s: float = 0.5
    coast_timeout_s: float = 40.0
    rest_s: float = 0.5

    def __post_init__(self) -> None:
        if not self.speeds_rad_per_s or not self.ratios:
            raise InvalidParameterError("SpinDownOptions: speeds_rad_per_s and ratios must not be empty")
        for v in self.speeds_rad_per_s:
            check_positive("SpinDownOptions", speeds_rad_per_s=v)
        check_ratio("SpinDownOptions", ratios=self.ratios)
        check_positive("SpinDownOptions", ratio_rate_per_s=self.ratio_rate_per_s,
                       spin_up_timeout_s=self.spin_up_timeout_s, coast_timeout_s=self.coast_timeout_s,
                       stop_speed_rad_per_s=self.stop_speed_rad_per_s)
        check_nonnegative("SpinDownOptions", init_time_s=self.init_time_s, ratio_settle_s=self.ratio_settle_s,
                          speed_hold_s=self.speed_hold_s, rest_s=self.rest_s,
                          speed_tolerance_fraction=self.speed_tolerance_fraction)


class SpinDownPlan(ControlledPlan):
    """Drive to speed, release, coast to rest; for each ratio and speed."""

    name = "spin-down"
    options_class = SpinDownOptions
    extra_columns: ClassVar[tuple[str, ...]] = ("flywheel_speed_target_rad_per_s", "run_index")

    def duration_s(self) -> float:
        """Upper bound (every spin-up and coast running to its timeout)."""
        o = self.options
        transitions = sum(abs(b - a) for a, b in zip(o.ratios, o.ratios[1:])) / o.ratio_rate_per_s
        per_run = o.spin_up_timeout_s + o.coast_timeout_s + o.rest_s
        return o.init_time_s + transitions + len(o.ratios) * (o.ratio_settle_s + len(o.speeds_rad_per_s) * per_run)

    def on_start(self) -> None:
        o = self.options
        self._runs = [(r, v) for r in o.ratios for v in o.speeds_rad_per_s]
        self._run = 0
        self._state = "settle"
        self._t_state = o.init_time_s
        self._ratio_from = o.ratios[0]
        self._above_since: float | None = None

    def _enter(self, state: str, t_s: float) -> None:
        self._state = state
        self._t_state = t_s
        self._above_since = None

    def control(self, t_s: float) -> ControlDecision:
        o = self.options
        if t_s < o.init_time_s:
            r = self.soft_init_ratio(t_s, o.init_time_s, o.ratios[0])
            return ControlDecision(ratio_desired=r, phase_index=0, extra=(0.0, 0.0))
        ratio, speed = self._runs[self._run]
        elapsed = t_s - self._t_state
        w = self.flywheel_velocity_rad_per_s
        run = float(self._run)
        if self._state == "settle":
            travel = abs(ratio - self._ratio_from) / o.ratio_rate_per_s
            if elapsed < travel:
                r = self._ratio_from + math.copysign(elapsed * o.ratio_rate_per_s, ratio - self._ratio_from)
                return ControlDecision(ratio_desired=r, phase_index=1, extra=(0.0, run))
            if elapsed >= travel + o.ratio_settle_s:
                self._enter("spin-up", t_s)
            return ControlDecision(ratio_desired=ratio, phase_index=1, extra=(0.0, run))
        if self._state == "spin-up":
            if w >= (1.0 - o.speed_tolerance_fraction) * speed:
                if self._above_since is None:
                    self._above_since = t_s
            else:
                self._above_since = None
            reached = self._above_since is not None and t_s - self._above_since >= o.speed_hold_s
            if reached or elapsed >= o.spin_up_timeout_s:
                self._enter("coast", t_s)
                return ControlDecision(ratio_desired=ratio, phase_index=3, extra=(0.0, run))
            return ControlDecision(ratio_desired=ratio, drive_torque_Nm=self.drill_torque_Nm(speed),
                                   phase_index=2, extra=(speed, run))
        if self._state == "coast":
            if abs(w) < o.stop_speed_rad_per_s or elapsed >= o.coast_timeout_s:
                self._enter("rest", t_s)
            return ControlDecision(ratio_desired=ratio, phase_index=3, extra=(0.0, run))
        # rest
        if elapsed >= o.rest_s:
            if self._run + 1 >= len(self._runs):
                return ControlDecision(ratio_desired=ratio, phase_index=4, extra=(0.0, run), done=True)
            self._run += 1
            next_ratio = self._runs[self._run][0]
            if next_ratio != ratio:
                self._ratio_from = ratio
                self._enter("settle", t_s)
            else:
                self._enter("spin-up", t_s)
        return ControlDecision(ratio_desired=ratio, phase_index=4, extra=(0.0, run))
