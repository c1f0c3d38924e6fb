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

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dhcvt.acquisition.control import CPA_FLYWHEEL_SPEED_RAD_PER_S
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
    reactive = True
    extra_columns: ClassVar[tuple[str, ...]] = ("flywheel_speed_target_rad_per_s", "run_index")

    def duration_s(self) -> float:
        """Upper bound (every spin-up and coast running to its timeout)."""
        o = self.options
        transitions = sum(abs(b - a) for a, b in zip(o.ratios, o.ratios[1:], strict=False)) / o.ratio_rate_per_s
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

    # -- set-point stream ---------------------------------------------------------------------
    # Ratio changes, rests and the timeouts are set-points made ahead; "speed reached" and
    # "flywheel stopped" are found on the host at block rate in the sample blocks (the flywheel
    # velocity estimate the target reports), and the next state starts at the first period not
    # yet sent: a spin-up then holds its speed, and a stopped flywheel rests, up to one
    # look-ahead longer than the reaction itself.

    def on_begin(self) -> None:
        n = self.end_period + 2
        self._phase_of = np.zeros(n, dtype=np.int64)
        self._run_of = np.zeros(n, dtype=np.int64)
        self._speed_of = np.zeros(n)
        self._next = 0
        self._above_run = 0.0  # time the flywheel has been above the spin-up threshold, s
        self._above_since_t: float | None = None

    def _enter_stream(self, state: str, t_s: float) -> None:
        self._state = state
        self._t_state = t_s
        self._above_since_t = None

    def fill_setpoints(self, block: np.ndarray, t_s: np.ndarray) -> None:
        from dhcvt.acquisition.target.blocks import DRIVE_SPEED, MODE_RATIO

        o = self.options
        n = block.shape[0]
        periods = block["period"]
        block["control_mode"] = MODE_RATIO
        ratio = np.empty(n)
        phase = np.empty(n, dtype=np.int64)
        speed_ref = np.zeros(n)
        run_of = np.empty(n, dtype=np.int64)
        i = 0
        n_init = int((t_s < o.init_time_s).sum())
        if n_init:
            ratio[:n_init], phase[:n_init], run_of[:n_init] = o.ratios[0], 0, 0
            if o.init_time_s > 0:
                block["ref_blend"][:n_init] = smoothstep_array(t_s[:n_init] / o.init_time_s)
            i = n_init
        while i < n:
            r, v = self._runs[self._run]
            t = t_s[i:]
            elapsed = t - self._t_state
            run_of[i:] = self._run
            if self._state == "done":
                ratio[i:], phase[i:] = r, 4
                break
            if self._state == "settle":
                travel = abs(r - self._ratio_from) / o.ratio_rate_per_s
                over = np.nonzero(elapsed >= travel + o.ratio_settle_s)[0]
                j = int(over[0]) + 1 if over.size else t.size
                ramp = self._ratio_from + np.copysign(elapsed[:j] * o.ratio_rate_per_s, r - self._ratio_from)
                ratio[i:i + j] = np.where(elapsed[:j] < travel, ramp, r)
                phase[i:i + j] = 1
                i += j
                if over.size:
                    self._enter_stream("spin-up", float(t_s[i - 1]))
                continue
            if self._state == "spin-up":
                over = np.nonzero(elapsed >= o.spin_up_timeout_s)[0]
                j = int(over[0]) if over.size else t.size
                ratio[i:i + j], phase[i:i + j], speed_ref[i:i + j] = r, 2, v
                i += j
                if over.size:
                    ratio[i], phase[i] = r, 3  # the timeout period: drill removed
                    self._enter_stream("coast", float(t_s[i]))
                    i += 1
                continue
            if self._state == "coast":
                over = np.nonzero(elapsed >= o.coast_timeout_s)[0]
                j = int(over[0]) + 1 if over.size else t.size
                ratio[i:i + j], phase[i:i + j] = r, 3
                i += j
                if over.size:
                    self._enter_stream("rest", float(t_s[i - 1]))
                continue
            # rest
            over = np.nonzero(elapsed >= o.rest_s)[0]
            j = int(over[0]) + 1 if over.size else t.size
            ratio[i:i + j], phase[i:i + j] = r, 4
            i += j
            if over.size:
                self._next_run(float(t_s[i - 1]), int(periods[i - 1]))
        block["ratio_ref"] = ratio
        block["phase_index"] = phase
        block["drive_mode"] = np.where(phase == 2, DRIVE_SPEED, 0)
        block["flywheel_speed_ref_rad_per_s"] = speed_ref
        lo, hi = int(periods[0]), int(periods[-1]) + 1
        if hi <= self._phase_of.shape[0]:
            self._phase_of[lo:hi], self._run_of[lo:hi], self._speed_of[lo:hi] = phase, run_of, speed_ref
        self._next = hi

    def _next_run(self, t_s: float, period: int) -> None:
        ratio = self._runs[self._run][0]
        if self._run + 1 >= len(self._runs):
            self._state = "done"
            self.end_period = min(self.end_period, period)
            return
        self._run += 1
        if self._runs[self._run][0] != ratio:
            self._ratio_from = ratio
            self._enter_stream("settle", t_s)
        else:
            self._enter_stream("spin-up", t_s)

    def observe(self, samples: np.ndarray) -> None:
        """Speed reached (spin-up) and flywheel stopped (coast), found at block rate."""
        o = self.options
        if samples.shape[0] == 0 or self._state not in ("spin-up", "coast"):
            return
        periods = samples["period"]
        lo, hi = int(periods[0]), int(periods[-1]) + 1
        if hi > self._phase_of.shape[0]:
            return
        phase, run = self._phase_of[lo:hi], self._run_of[lo:hi]
        w = samples["flywheel_velocity_est_rad_per_s"]
        t = periods * self.dt_s
        nxt_t = self._next * self.dt_s
        if self._state == "spin-up":
            speed = self._runs[self._run][1]
            sel = np.nonzero((phase == 2) & (run == self._run))[0]
            if sel.size:
                above = w[sel] >= (1.0 - o.speed_tolerance_fraction) * speed
                since = self._above_since_t
                ts = t[sel]
                # when the flywheel last went above the threshold, for each sample
                last_below = np.maximum.accumulate(np.where(~above, np.arange(sel.size), -1))
                start_t = np.where(last_below >= 0, ts[np.minimum(last_below + 1, sel.size - 1)], np.nan)
                if since is not None:
                    start_t = np.where(last_below < 0, since, start_t)
                else:
                    start_t = np.where(last_below < 0, ts[0], start_t)
                ok = above & (ts - start_t >= o.speed_hold_s)
                hit = np.nonzero(ok)[0]
                self._above_since_t = None if not above[-1] else float(start_t[-1])
                if hit.size:
                    self._enter_stream("coast", nxt_t)
            return
        sel = np.nonzero((phase == 3) & (run == self._run))[0]
        if sel.size and np.any(np.abs(w[sel]) < o.stop_speed_rad_per_s):
            self._enter_stream("rest", nxt_t)

    def extra_logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        periods = samples["period"]
        lo, hi = int(periods[0]), int(periods[-1]) + 1
        return [self._speed_of[lo:hi].copy(), self._run_of[lo:hi].astype(float)]
