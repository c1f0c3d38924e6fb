"""Ratio feedback on top of the hysteresis feed-forward (report §6.2, recommendation 1).

The report's first recommendation asks for the identified inverse hysteresis as a feed-forward
in the ratio controller *and* "a conventional proportional integral feedback controller ...
added to the feed-forward controller to increase the accuracy together with eliminating the
steady state error". This module is that PI. It closes a slow loop on the **measured** ratio,
r_m = ω_l/ω_f from the target's encoder velocity estimates (report eq. 5.2; never the simulator's
truth), around the fast motor-angle loop of the ratio controller.

Where the correction enters
---------------------------
On the **desired sphere angle, before the inverse** (the compensator hook of
:mod:`acquisition.control.ratio_controller`)::

    φ_des = Φ(r_des)                         Φ: inverse of eq. 5.1, Φ(r) = atan(r_fr²(r + 1 + X)/X)
    φ_ref,k = φ_ref,k−1 + a·(φ_des,k − φ_ref,k−1),  a = dt/(τ_m + dt)     reference model
    e_k   = φ_ref,k − Φ(r_m,k)               sphere-angle error of the measured ratio, rad
    I_k   = clamp(I_{k−1} + K_i·dt·e_k, ±Δφ_max)   unless |K_p·e_k + I_{k−1}| ≥ Δφ_max with the sign of e_k
                                               (and only while the feedback acts, see below)
    Δφ_k  = clamp(K_p·e_k + I_k, ±Δφ_max)
    θ_cmd = H⁻¹(φ_des + Δφ_k)                (or the nominal map without a compensator)

Entering before H⁻¹ keeps the plant the PI sees close to unity: H⁻¹ cancels the mechanism's
backlash and lag, so a correction Δφ moves the sphere by ≈Δφ whatever the direction history. A
correction added to the motor command *after* H⁻¹ would have to cross the play by itself on
every reversal (a dead zone of ≈2·1.8° of sphere angle inside the loop). The error is taken against
a **reference model** of the feed-forward path, a first-order lag τ_m = 1/ω_b of the ratio
controller's closed motor loop (ω_b ≈ 100 rad/s): the PI corrects what the feed-forward leaves
(the static model error of H⁻¹), not the lag of the inner loop, which disappears by itself at the
end of a ramp; integrating that lag during a ramp would release it after the ramp as overshoot.
φ_ref starts at the first φ_des and follows φ_des in every period the feedback is stepped. The
error is formed in sphere-angle units through Φ so that the loop gain does not vary with the slope dr/dφ of
eq. 5.1 (≈9.2 per rad at r = 0, larger at the ends of the range). The gravity feed-forward of the
ratio controller is evaluated at the corrected angle φ_des + Δφ (where the sphere is sent).

Anti-windup: **clamping** (conditional integration). The integral is not updated while the
output K_p·e + I is at or beyond ±Δφ_max in the direction of the error, and is itself bounded to
±Δφ_max; so it never stores more than the correction the loop may apply, and it leaves the limit
as soon as the error changes sign. The controller also holds it (``active=False``) in a period
after the compensator clamped its command to the identified motor range (its ``clamped`` flag,
the target's ``STATUS_COMP_CLAMPED``): beyond that range no correction can reach the sphere.

Minimum flywheel speed: the measured ratio is ω_l/ω_f; below |ω_f| < ω_min (and when ω_f or
ω_l is not finite) it is not measurable. The feedback then **holds** its integrator and does
not act on the error: Δφ = I (the correction learnt at speed, no proportional part, no
integration), which is bumpless when the flywheel slows down or spins up. The same hold applies
to periods in which the set-point row does not ask for the feedback (the target's
``FLAG_RATIO_FEEDBACK``). Before anything was learnt, I = 0: nothing changes.

Tuning from the loop physics (:meth:`RatioFeedbackParams.design`)
-----------------------------------------------------------------
With H⁻¹ good, Δφ → φ is the ratio controller's closed motor loop, ≈1/(1 + s/ω_b) with
ω_b ≈ 100 rad/s (report §2.2.4), followed by the measurement: the causal Kalman velocity
estimators (≈20 Hz, ≈125 rad/s) and Φ. The plant has unity static gain, so an integral alone,
L(s) ≈ (K_i/s)·1/(1 + s/ω_b)·1/(1 + s/ω_e), crosses over at ω_c ≈ K_i. The design takes
K_i = ω_c = ω_b/10 = 10 rad/s: a decade below the ratio loop, so the loops do not interact, and
the phase lag of the inner loop and the estimator at ω_c is ≈6° + ≈5° (phase margin ≈80°). The
time constant 1/K_i = 0.1 s removes a static error well within a staircase hold (≥ 1 s), and the
reference model takes τ_m = 1/ω_b.

The design has **no proportional part** (K_p = 0; the parameter exists): below crossover a P
part adds nothing to an integral on a unity-gain plant, and above it it passes the measured
ratio's noise (the velocity estimates', every period) straight into the sphere-angle command.
Through H⁻¹ that is worse than on a linear plant: each reversal of the command restarts the
inverse's play operators, whose slope right after a reversal (1/w₀ of the zero-threshold
operator) is several times the average 1/Σw, so the jitter reaches the motor amplified and the
mechanism's stick-slip (LuGre friction at the frame) turns it into a hunting cycle. Measured on
the as-built simulator (staircase ±2.5, seed 0): with K_p = 1/4 the ratio hunted at ≈8 rad/s
with ≈0.06 amplitude during the ramps; with K_p = 0 it does not.

Examples
--------
>>> p = RatioFeedbackParams.design(ratio_loop_bandwidth_rad_per_s=100.0)
>>> p.integral_gain_per_s, p.proportional_gain, p.reference_time_constant_s
(10.0, 0.0, 0.01)
>>> fb = RatioFeedback(RatioFeedbackParams(integral_gain_per_s=10.0), dt_s=0.001)
>>> phi = lambda r: 0.1 * r          # a linear Φ for the example
>>> round(fb.step(0.05, phi, 20.0, 0.0), 12)   # error 0.05 rad (τ_m = 0): one period of K_i·dt·e
0.0005
>>> round(fb.step(0.05, phi, 1.0, 0.0), 12)    # flywheel below 5 rad/s: the integral held
0.0005
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, SupportsFloat

from dhcvt.hysteresis.errors import InvalidParameterError

#: Largest correction of the desired sphere angle the feedback may apply, rad: 2.5°, more than
#: the mechanism's hysteresis half-width (≈1.8°, DESIGN §3) so the feedback can undo a whole
#: loop's error, small enough that a faulty measurement cannot steer the sphere far.
DEFAULT_CORRECTION_LIMIT_RAD = math.radians(2.5)

#: Flywheel speed below which the ratio is not measured for the feedback, rad/s. The velocity
#: estimate's noise is ≈constant in rad/s, so the ratio's noise grows as 1/ω_f: at 5 rad/s it is
#: 4× that of the staircase's 20 rad/s, the most the proportional part (¼) should pass.
DEFAULT_MIN_FLYWHEEL_SPEED_RAD_PER_S = 5.0


@dataclass(frozen=True)
class RatioFeedbackParams:
    """Gains and limits of the ratio feedback (module docstring).

    Parameters
    ----------
    integral_gain_per_s : float
        K_i, 1/s (rad of correction per rad·s of sphere-angle error); ≥ 0.
    proportional_gain : float
        K_p, rad per rad (dimensionless); ≥ 0.
    correction_limit_rad : float
        Δφ_max, bound of the correction and of the integral, rad (> 0).
    min_flywheel_speed_rad_per_s : float
        ω_min, below which the feedback holds, rad/s (> 0).
    reference_time_constant_s : float
        τ_m of the reference model, s (≥ 0; 0: the error against φ_des itself).
    """

    integral_gain_per_s: float
    proportional_gain: float = 0.0
    correction_limit_rad: float = DEFAULT_CORRECTION_LIMIT_RAD
    min_flywheel_speed_rad_per_s: float = DEFAULT_MIN_FLYWHEEL_SPEED_RAD_PER_S
    reference_time_constant_s: float = 0.0

    def __post_init__(self) -> None:
        v = self.reference_time_constant_s
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise InvalidParameterError(f"RatioFeedbackParams.reference_time_constant_s must be finite and >= 0, got {v!r}")
        for name in ("integral_gain_per_s", "proportional_gain"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"RatioFeedbackParams.{name} must be finite and >= 0, got {v!r}")
        for name in ("correction_limit_rad", "min_flywheel_speed_rad_per_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidParameterError(f"RatioFeedbackParams.{name} must be finite and > 0, got {v!r}")

    @classmethod
    def design(
        cls,
        ratio_loop_bandwidth_rad_per_s: float = 100.0,
        *,
        separation: float = 10.0,
        proportional_gain: float = 0.0,
        **options: Any,
    ) -> RatioFeedbackParams:
        """K_i = ω_c = ω_b/separation (a pure-integral crossover a decade below the ratio loop)."""
        if not (math.isfinite(ratio_loop_bandwidth_rad_per_s) and ratio_loop_bandwidth_rad_per_s > 0):
            raise InvalidParameterError(
                f"ratio_loop_bandwidth_rad_per_s must be finite and > 0, got {ratio_loop_bandwidth_rad_per_s!r}")
        if not (math.isfinite(separation) and separation > 1):
            raise InvalidParameterError(f"separation must be finite and > 1, got {separation!r}")
        options.setdefault("reference_time_constant_s", 1.0 / float(ratio_loop_bandwidth_rad_per_s))
        return cls(integral_gain_per_s=float(ratio_loop_bandwidth_rad_per_s) / float(separation),
                   proportional_gain=float(proportional_gain), **options)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RatioFeedbackParams:
        return cls(**d)


class RatioFeedback:
    """The PI of the module docstring; ``step(...) -> Δφ`` once per period, ``reset()``.

    Parameters
    ----------
    params : RatioFeedbackParams
    dt_s : float
        Control period, s.
    """

    def __init__(self, params: RatioFeedbackParams, dt_s: float) -> None:
        if not isinstance(params, RatioFeedbackParams):
            raise InvalidParameterError(f"RatioFeedback: params must be RatioFeedbackParams, got {type(params).__name__}")
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InvalidParameterError(f"RatioFeedback: dt_s must be finite and > 0, got {dt_s!r}")
        self.params = params
        self.dt_s = float(dt_s)
        self._alpha = self.dt_s / (params.reference_time_constant_s + self.dt_s)
        self.reset()

    def reset(self) -> None:
        """Integral back to 0 (nothing learnt), reference model unset."""
        self.integral_rad = 0.0
        self.reference_rad = math.nan
        self.acting = False

    def step(
        self,
        sphere_angle_desired_rad: float,
        sphere_angle_of_ratio: Callable[[float], SupportsFloat],
        flywheel_velocity_rad_per_s: float,
        load_velocity_rad_per_s: float,
        *,
        active: bool = True,
    ) -> float:
        """Correction Δφ (rad) to add to the desired sphere angle this period.

        ``sphere_angle_of_ratio`` is Φ, the inverse of eq. 5.1 (``RatioMap.sphere_angle_rad``).
        ``active`` False: hold (as below the minimum flywheel speed).
        """
        p = self.params
        w_f = float(flywheel_velocity_rad_per_s)
        w_l = float(load_velocity_rad_per_s)
        phi = float(sphere_angle_desired_rad)
        ref = self.reference_rad
        ref = phi if ref != ref else ref + self._alpha * (phi - ref)
        self.reference_rad = ref
        integral = self.integral_rad
        limit = p.correction_limit_rad
        if not (active and math.isfinite(w_f) and math.isfinite(w_l) and abs(w_f) >= p.min_flywheel_speed_rad_per_s):
            self.acting = False
            return integral
        self.acting = True
        e = ref - float(sphere_angle_of_ratio(w_l / w_f))
        kp_e = p.proportional_gain * e
        u = kp_e + integral
        # clamping anti-windup: no integration while the output is at its limit in the error's direction
        if not (abs(u) >= limit and e * u > 0):
            candidate = integral + p.integral_gain_per_s * self.dt_s * e
            candidate = -limit if -limit > candidate else candidate
            integral = limit if limit < candidate else candidate
            self.integral_rad = integral
        u = kp_e + integral
        u = -limit if -limit > u else u
        return limit if limit < u else u
