"""``staircase``: static hysteresis staircase (report exp. 3, figs. 5.12–5.13).

Steady states every ``step`` in ratio from ``ratio_min`` to ``ratio_max`` and back down, with the
flywheel driven. Each level is reached by a ramp at ``transition_rate_per_s`` and then held for at
least ``min_hold_s`` and until the *measured* ratio ω_l/ω_f has settled — its mean over the
second half of the last ``settle_window_s`` is within ``settle_tolerance`` of the first half's —
or ``max_hold_s`` has passed.
The logged ``level_settled_flag`` is 1 on hold samples where the measured ratio has been steady
over the preceding ``settle_window_s`` (its mean over the second half of the window within
``settle_tolerance`` of the first half's): those samples are the static points of the hysteresis
curve.

Phases: 0 soft initialisation to ``ratio_min``, 1 transition, 2 hold.

Examples
--------
>>> plan = StaircasePlan()
>>> plan.levels[:3], plan.levels[14], len(plan.levels)
((-3.5, -3.0, -2.5), 3.5, 29)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from dhcvt.acquisition.control import RatioController
from dhcvt.acquisition.plans.base import (
    ControlledPlan,
    PlanOptions,
    check_nonnegative,
    check_positive,
    check_ratio,
    smoothstep_array,
)
from dhcvt.hysteresis.errors import InvalidParameterError


@dataclass(frozen=True)
class StaircaseOptions(PlanOptions):
    """Options of ``staircase``.

    Parameters
    ----------
    step : float
        Level spacing in ratio (report: 0.5).
    transition_rate_per_s : float
        Ramp rate between levels, ratio per second.
    min_hold_s, max_hold_s : float
        Shortest and longest hold of a level, s.
    settle_window_s : float
        Window over which the measured ratio must be steady, s.
    settle_tolerance : float
        Allowed change of the measured ratio's mean between the window's two halves
        (dimensionless).
    """

    ratio_min: float = -3.5
    ratio_max: float = 3.5
    step: float = 0.5
    init_time_s: float = 5.0
    transition_rate_per_s: float = 0.5
    min_hold_s: float = 1.5
    max_hold_s: float = 6.0
    settle_window_s: float = 0.5
    settle_tolerance: float = 0.005
    flywheel_speed_rad_per_s: float = 20.0
    compensator: Any = None
    ratio_feedback: bool = False
    ratio_feedback_crossover_rad_per_s: float | None = None

    def __post_init__(self) -> None:
        check_ratio("StaircaseOptions", ratio_min=self.ratio_min, ratio_max=self.ratio_max)
        check_positive("StaircaseOptions", step=self.step, transition_rate_per_s=self.transition_rate_per_s,
                       max_hold_s=self.max_hold_s, settle_window_s=self.settle_window_s,
                       settle_tolerance=self.settle_tolerance, ratio_span=self.ratio_max - self.ratio_min)
        check_nonnegative("StaircaseOptions", init_time_s=self.init_time_s, min_hold_s=self.min_hold_s,
                          flywheel_speed_rad_per_s=self.flywheel_speed_rad_per_s)
        if self.min_hold_s > self.max_hold_s:
            raise InvalidParameterError(
                f"StaircaseOptions: min_hold_s ({self.min_hold_s}) must not exceed max_hold_s ({self.max_hold_s})"
            )


class StaircasePlan(ControlledPlan):
    """Hold-until-settled ratio levels up and down the range."""

    name = "staircase"
    options_class = StaircaseOptions
    reactive = True
    extra_columns: ClassVar[tuple[str, ...]] = ("level_index", "level_settled_flag")

    def __init__(self, options: StaircaseOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        o = self.options
        n = int(math.floor((o.ratio_max - o.ratio_min) / o.step + 1e-9))
        up = [o.ratio_min + k * o.step for k in range(n + 1)]
        down = up[-2::-1]
        self.levels: tuple[float, ...] = tuple(round(x, 12) for x in up + down)
        from dhcvt.acquisition.plans.cpa import load_compensator_object

        self.compensator = load_compensator_object(o.compensator)

    def make_ratio_controller(self, params: Any) -> RatioController:
        return RatioController.from_rig(params, self.dt_s, compensator=self.compensator)

    def duration_s(self) -> float:
        """Upper bound: every level held ``max_hold_s`` (the plan ends earlier when levels settle)."""
        o = self.options
        transitions = sum(abs(b - a) for a, b in zip(self.levels, self.levels[1:], strict=False)) / o.transition_rate_per_s
        return o.init_time_s + transitions + len(self.levels) * o.max_hold_s

    # -- set-point stream ---------------------------------------------------------------------
    # The levels and ramps are set-points; the settling test runs on the host at block rate on
    # the measured ratio of the sample blocks (the same test as above, over the same window).
    # A level that settles is left at the first period not yet sent (in-process: the next
    # block); a level that does not is left after max_hold_s, decided when the set-points are
    # made. So a settled level is held up to one look-ahead longer than it took to settle.

    def plan_compensator(self) -> tuple[Any, Any]:
        from dhcvt.acquisition.plans.cpa import _compensator_document

        return _compensator_document(self.options.compensator), self.compensator

    def control_document(self) -> dict[str, Any]:
        from dhcvt.acquisition.plans.base import ratio_feedback_params
        from dhcvt.acquisition.target.documents import control_document

        return control_document(self.rig_params, ratio_controller=self.controller.params,
                                interlock_limits=getattr(self, "interlock_limits", None),
                                ratio_feedback=ratio_feedback_params(self.options,
                                                                     self.controller.params.bandwidth_rad_per_s))

    def on_begin(self) -> None:
        n = self.end_period + 2
        self._level_of = np.zeros(n)
        self._phase_of = np.zeros(n, dtype=np.int64)
        self._flag_of = np.zeros(n)
        self._s_level = 0
        self._s_from = self.levels[0]
        self._s_t_level = self.options.init_time_s
        self._s_hold_start: float | None = self.options.init_time_s
        self._s_next = 0  # first period not yet made
        self._hold_t: list[np.ndarray] = []
        self._hold_r: list[np.ndarray] = []
        self._hold_level = -1
        self._s_finished = False

    def _advance_level(self, t_s: float, period: int) -> None:
        if self._s_level + 1 >= len(self.levels):
            self._s_finished = True
            self.end_period = min(self.end_period, period)
            return
        self._s_from = self.levels[self._s_level]
        self._s_level += 1
        self._s_t_level = t_s
        self._s_hold_start = None

    def fill_setpoints(self, block: np.ndarray, t_s: np.ndarray) -> None:
        from dhcvt.acquisition.target.blocks import (
            DRIVE_SPEED,
            FLAG_COMPENSATION,
            FLAG_RATIO_FEEDBACK,
            MODE_RATIO,
        )

        o = self.options
        n = block.shape[0]
        block["control_mode"] = MODE_RATIO
        block["drive_mode"] = DRIVE_SPEED
        block["flywheel_speed_ref_rad_per_s"] = float(o.flywheel_speed_rad_per_s)
        flags = FLAG_COMPENSATION if self.compensator is not None else 0
        if o.ratio_feedback:
            flags |= FLAG_RATIO_FEEDBACK
        block["flags"] = flags
        periods = block["period"]
        ratio = np.empty(n)
        phase = np.empty(n, dtype=np.int64)
        level = np.empty(n)
        i = 0
        init = t_s < o.init_time_s
        n_init = int(init.sum())
        if n_init:
            ratio[:n_init] = self.levels[0]
            phase[:n_init] = 0
            level[:n_init] = 0.0
            if o.init_time_s > 0:
                block["ref_blend"][:n_init] = smoothstep_array(t_s[:n_init] / o.init_time_s)
            i = n_init
        while i < n:
            target = self.levels[self._s_level]
            if self._s_finished:
                ratio[i:], phase[i:], level[i:] = target, 2, float(self._s_level)
                break
            t = t_s[i:]
            if self._s_hold_start is None:  # transition
                dist = abs(target - self._s_from)
                elapsed = t - self._s_t_level
                reached = np.nonzero(elapsed * o.transition_rate_per_s >= dist)[0]
                j = int(reached[0]) if reached.size else t.size
                ramp = self._s_from + np.copysign(elapsed[:j] * o.transition_rate_per_s, target - self._s_from)
                ratio[i:i + j], phase[i:i + j], level[i:i + j] = ramp, 1, float(self._s_level)
                i += j
                if i < n:
                    self._s_hold_start = float(t_s[i])
                continue
            held = t - self._s_hold_start
            over = np.nonzero(held >= o.max_hold_s)[0]
            j = int(over[0]) if over.size else t.size
            end = j + 1 if over.size else j
            ratio[i:i + end], phase[i:i + end], level[i:i + end] = target, 2, float(self._s_level)
            i += end
            if over.size:
                self._advance_level(float(t_s[i - 1]), int(periods[i - 1]))
        block["ratio_ref"] = ratio
        block["phase_index"] = phase
        lo, hi = int(periods[0]), int(periods[-1]) + 1
        if hi <= self._level_of.shape[0]:
            self._level_of[lo:hi] = level
            self._phase_of[lo:hi] = phase
        self._s_next = hi

    def observe(self, samples: np.ndarray) -> None:
        """Settling test on the hold samples (block rate); a settled level is left."""
        o = self.options
        if samples.shape[0] == 0:
            return
        periods = samples["period"]
        lo, hi = int(periods[0]), int(periods[-1]) + 1
        if hi > self._phase_of.shape[0]:
            return
        phase = self._phase_of[lo:hi]
        level = self._level_of[lo:hi]
        t = periods * self.dt_s
        measured = samples["ratio_measured"]
        flags = np.zeros(samples.shape[0])
        settled_at = None
        for lev in np.unique(level[phase == 2]):
            sel = (phase == 2) & (level == lev)
            if int(lev) != self._hold_level:  # a new hold: the window starts empty
                self._hold_level = int(lev)
                self._hold_t, self._hold_r = [], []
            self._hold_t.append(t[sel])
            self._hold_r.append(measured[sel])
            ht = np.concatenate(self._hold_t)
            hr = np.concatenate(self._hold_r)
            self._hold_t, self._hold_r = [ht], [hr]
            m = np.arange(ht.size - int(sel.sum()), ht.size)
            start = np.searchsorted(ht, ht[m] - o.settle_window_s - 1e-9, side="left")
            count = m - start + 1
            half = count // 2
            csum = np.concatenate([[0.0], np.cumsum(hr)])
            with np.errstate(invalid="ignore", divide="ignore"):
                first = (csum[start + half] - csum[start]) / half
                second = (csum[m + 1] - csum[start + half]) / (count - half)
            full = ht[m] - ht[start] >= o.settle_window_s - 1.5 * self.dt_s
            steady = full & (half > 0) & (np.abs(second - first) < o.settle_tolerance)
            held = ht[m] - ht[0]
            flags[sel] = np.where((held >= o.settle_window_s) & steady, 1.0, 0.0)
            settled = np.nonzero((held >= o.min_hold_s) & steady)[0]
            if settled.size and int(lev) == self._s_level and self._s_hold_start is not None and settled_at is None:
                settled_at = int(periods[sel][settled[0]])
        self._flag_of[lo:hi] = flags
        if settled_at is not None and not self._s_finished:
            nxt = self._s_next
            self._flag_of[settled_at] = 1.0
            if self._s_level + 1 >= len(self.levels):
                self._s_finished = True
                self.end_period = min(self.end_period, settled_at)
            else:
                self._advance_level(nxt * self.dt_s, nxt - 1)

    def extra_logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        periods = samples["period"]
        lo, hi = int(periods[0]), int(periods[-1]) + 1
        return [self._level_of[lo:hi].copy(), self._flag_of[lo:hi].copy()]
