"""Servo (load position) controller: PD with a derivative filter (report §2.4, §4.3–4.6).

Controller (report eq. 2.5)::

    C(s) = K_p · (1 + s·τ_z) / (1 + s·τ_p),       τ_z > τ_p

tuned by the rules of thumb for a rigid mass P(s) = 1/(I_total·s²) (eq. 2.6–2.8, 4.9)::

    K_p = ω_c²·I_total / √β,    τ_z = √β / ω_c,    τ_p = 1 / (√β·ω_c) = τ_z / β

with the crossover frequency from the motion profile and the allowed tracking error (eq. 4.7)::

    ω_c = sqrt(a_max·√β / e_max)

Two notes on the report's printed numbers
-----------------------------------------
* Eq. 4.6 prints ``a_max = 4·h_m / t_m = 4·4/2 = 8 rad/s²``. That formula is not an acceleration
  (rad/s); the maximum acceleration of a second-order (bang-bang acceleration) stroke of height
  h_m in time t_m is ``4·h_m / t_m² = 4 rad/s²``. The report's ω_c = 224.9 rad/s follows from the
  printed 8, so :func:`design_servo_pd` offers both rules: ``acceleration_rule="report"``
  (default: reproduces eq. 4.6–4.13) and ``acceleration_rule="kinematic"`` (4·h_m/t_m², which
  gives ω_c ≈ 159.0 rad/s). :mod:`acquisition.control.profile` always uses the kinematic value.
* Eq. 4.7 prints ``e_max = 0.00005``; its text says 0.5 mrad, and only 0.0005 rad gives the
  printed 224.9 rad/s (0.00005 would give 711 rad/s). We use 0.0005 rad.

Loop analysis on P(s) = 1/(I_total·s²)
--------------------------------------
For the rule-of-thumb tuning the loop gain is exactly 1 at ω_c and the phase margin has the closed
form ``PM = atan(√β) − atan(1/√β) = asin((β−1)/(β+1))``: 54.90° at 224.94 rad/s for β = 10
(exact design: K_p = 38.08 N·m/rad; the report's 38.06 comes from the rounded ω_c = 224.9). With
the report's rounded values (38.06, 0.0141, 0.00141) we compute 54.90° at 225.30 rad/s. The report
prints 55.23° at 225 rad/s; the 0.33° difference is not explained by rounding (it may come from
the 20-sim plant it analysed, which is not exactly 1/(I·s²)). For the modified tuning (K_p = 9,
τ_z = 0.0141 s, β = 15, τ_p = τ_z/β = 0.00094 s, eq. 4.14) the crossover solves
``K_p²(1 + ω²τ_z²) = I²ω⁴(1 + ω²τ_p²)``, a cubic in ω²; we compute ω_c = 73.78 rad/s and
PM = 42.16° (report: 75 rad/s and 44.59°, read off its Bode plot, fig. 4.10).

Examples
--------
>>> d = design_servo_pd()
>>> round(d.proportional_gain_Nm_per_rad, 2), round(d.zero_time_constant_s, 4)
(38.08, 0.0141)
>>> round(d.crossover_rad_per_s, 1)
224.9
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError

#: Report eq. 4.8: I_total = I_system + I_load (kg·m²).
REPORT_TOTAL_INERTIA_KG_M2 = 2.38e-3
#: Report fig. 4.5 / eq. 4.6: stroke h_m (rad) and stroke time t_m (s).
REPORT_STROKE_RAD = 4.0
REPORT_STROKE_TIME_S = 2.0
#: Report eq. 4.7: derivative gain limitation β and maximum tracking error (0.5 mrad).
REPORT_BETA = 10.0
REPORT_MAX_TRACKING_ERROR_RAD = 0.5e-3
#: Report eq. 4.14: the modified tuning.
MODIFIED_PROPORTIONAL_GAIN_NM_PER_RAD = 9.0
MODIFIED_ZERO_TIME_CONSTANT_S = 0.0141
MODIFIED_BETA = 15.0

_ACCELERATION_RULES = ("report", "kinematic")


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise InvalidParameterError(f"{name} must be finite and > 0, got {value!r}")
    return value


@dataclass(frozen=True)
class ServoPDParams:
    """A PD controller with derivative filter, C(s) = K_p(1 + sτ_z)/(1 + sτ_p) (eq. 2.5).

    Parameters
    ----------
    proportional_gain_Nm_per_rad : float
        K_p, N·m per rad of load position error.
    zero_time_constant_s : float
        τ_z = 1/ω_z, s (where the derivative action begins).
    pole_time_constant_s : float
        τ_p = 1/ω_p, s (where it ends); must be smaller than τ_z.
    crossover_rad_per_s : float
        The design crossover ω_c, rad/s (informative; 0 when the tuning was set by hand).
    beta : float
        Derivative gain limitation β = τ_z/τ_p (dimensionless, 8…20 typical, report §2.4).
    """

    proportional_gain_Nm_per_rad: float
    zero_time_constant_s: float
    pole_time_constant_s: float
    crossover_rad_per_s: float = 0.0
    beta: float = 0.0

    def __post_init__(self) -> None:
        _positive("ServoPDParams.proportional_gain_Nm_per_rad", self.proportional_gain_Nm_per_rad)
        _positive("ServoPDParams.zero_time_constant_s", self.zero_time_constant_s)
        _positive("ServoPDParams.pole_time_constant_s", self.pole_time_constant_s)
        if not self.zero_time_constant_s > self.pole_time_constant_s:
            raise InvalidParameterError(
                "ServoPDParams: zero_time_constant_s must exceed pole_time_constant_s (eq. 2.5 "
                f"condition τ_z > τ_p), got τ_z={self.zero_time_constant_s!r}, "
                f"τ_p={self.pole_time_constant_s!r}"
            )

    @property
    def derivative_gain_Nm_s_per_rad(self) -> float:
        """K_p·τ_z, the numerator's s coefficient (eq. 4.13 prints 0.5366)."""
        return self.proportional_gain_Nm_per_rad * self.zero_time_constant_s

    def frequency_response(self, omega_rad_per_s: np.ndarray | float) -> np.ndarray:
        """C(jω), complex, N·m/rad."""
        jw = 1j * np.asarray(omega_rad_per_s, dtype=float)
        return self.proportional_gain_Nm_per_rad * (1 + jw * self.zero_time_constant_s) / (
            1 + jw * self.pole_time_constant_s
        )

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ServoPDParams:
        return cls(**d)


def max_acceleration_rad_per_s2(
    stroke_rad: float = REPORT_STROKE_RAD,
    stroke_time_s: float = REPORT_STROKE_TIME_S,
    *,
    acceleration_rule: str = "report",
) -> float:
    """Maximum acceleration of a second-order stroke, rad/s² (report eq. 4.6).

    ``"kinematic"``: 4·h_m/t_m² (bang-bang acceleration over the stroke; 4 rad/s² for the
    report's stroke). ``"report"``: 4·h_m/t_m as eq. 4.6 prints it (numerically 8 for h_m = 4 rad,
    t_m = 2 s; needed to reproduce ω_c = 224.9 rad/s).
    """
    h = _positive("stroke_rad", stroke_rad)
    t = _positive("stroke_time_s", stroke_time_s)
    if acceleration_rule == "report":
        return 4.0 * h / t
    if acceleration_rule == "kinematic":
        return 4.0 * h / (t * t)
    raise InvalidParameterError(
        f"acceleration_rule must be one of {_ACCELERATION_RULES}, got {acceleration_rule!r}"
    )


def crossover_from_tracking_error(
    max_acceleration_rad_per_s2: float, beta: float, max_tracking_error_rad: float
) -> float:
    """ω_c = sqrt(a_max·√β / e_max), rad/s (report eq. 4.7)."""
    a = _positive("max_acceleration_rad_per_s2", max_acceleration_rad_per_s2)
    b = _positive("beta", beta)
    e = _positive("max_tracking_error_rad", max_tracking_error_rad)
    return math.sqrt(a * math.sqrt(b) / e)


def rule_of_thumb_pd(crossover_rad_per_s: float, total_inertia_kg_m2: float, beta: float) -> ServoPDParams:
    """PD tuning for a rigid mass at crossover ω_c (report eq. 2.6–2.8).

    K_p = ω_c²·I/√β, τ_z = √β/ω_c, τ_p = 1/(√β·ω_c).
    """
    wc = _positive("crossover_rad_per_s", crossover_rad_per_s)
    inertia = _positive("total_inertia_kg_m2", total_inertia_kg_m2)
    b = _positive("beta", beta)
    if b <= 1.0:
        raise InvalidParameterError(f"beta must be > 1 (τ_z > τ_p), got {beta!r}")
    sb = math.sqrt(b)
    return ServoPDParams(
        proportional_gain_Nm_per_rad=wc * wc * inertia / sb,
        zero_time_constant_s=sb / wc,
        pole_time_constant_s=1.0 / (sb * wc),
        crossover_rad_per_s=wc,
        beta=b,
    )


def design_servo_pd(
    stroke_rad: float = REPORT_STROKE_RAD,
    stroke_time_s: float = REPORT_STROKE_TIME_S,
    beta: float = REPORT_BETA,
    max_tracking_error_rad: float = REPORT_MAX_TRACKING_ERROR_RAD,
    total_inertia_kg_m2: float = REPORT_TOTAL_INERTIA_KG_M2,
    *,
    acceleration_rule: str = "report",
) -> ServoPDParams:
    """Design the servo PD from the motion profile and the tracking spec (report eq. 4.6–4.13).

    Parameters
    ----------
    stroke_rad : float
        h_m, load stroke, rad (report: 4).
    stroke_time_s : float
        t_m, time of one stroke, s (report: 2).
    beta : float
        Derivative gain limitation β (report: 10).
    max_tracking_error_rad : float
        e_max, rad (report text: 0.5 mrad; eq. 4.7 prints 0.00005, see the module notes).
    total_inertia_kg_m2 : float
        I_total of the rigid plant 1/(I_total·s²), kg·m² (report eq. 4.8: 2.38e-3).
    acceleration_rule : {"report", "kinematic"}
        How a_max follows from the stroke (see :func:`max_acceleration_rad_per_s2`).

    Returns
    -------
    ServoPDParams
        With the report's defaults: K_p = 38.08 N·m/rad (report: 38.06, from ω_c rounded to
        224.9), τ_z = 0.0141 s, τ_p = 0.00141 s, ω_c = 224.94 rad/s.
    """
    a_max = max_acceleration_rad_per_s2(stroke_rad, stroke_time_s, acceleration_rule=acceleration_rule)
    wc = crossover_from_tracking_error(a_max, beta, max_tracking_error_rad)
    return rule_of_thumb_pd(wc, total_inertia_kg_m2, beta)


def modified_servo_pd(
    proportional_gain_Nm_per_rad: float = MODIFIED_PROPORTIONAL_GAIN_NM_PER_RAD,
    zero_time_constant_s: float = MODIFIED_ZERO_TIME_CONSTANT_S,
    beta: float = MODIFIED_BETA,
) -> ServoPDParams:
    """The report's modified tuning, K_p = 9, τ_z = 0.0141 s, β = 15, τ_p = τ_z/β (eq. 4.14).

    >>> p = modified_servo_pd()
    >>> round(p.derivative_gain_Nm_s_per_rad, 4), round(p.pole_time_constant_s, 5)
    (0.1269, 0.00094)
    """
    b = _positive("beta", beta)
    return ServoPDParams(
        proportional_gain_Nm_per_rad=proportional_gain_Nm_per_rad,
        zero_time_constant_s=zero_time_constant_s,
        pole_time_constant_s=zero_time_constant_s / b,
        crossover_rad_per_s=0.0,
        beta=b,
    )


@dataclass(frozen=True)
class LoopMargins:
    """Crossover and phase margin of L(s) = C(s)·P(s) on P(s) = 1/(I·s²).

    Attributes
    ----------
    crossover_rad_per_s : float
        ω where |L(jω)| = 1, rad/s.
    phase_margin_deg : float
        180° + arg L(jω_c), degrees.
    """

    crossover_rad_per_s: float
    phase_margin_deg: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LoopMargins:
        return cls(**d)


def loop_margins(params: ServoPDParams, inertia_kg_m2: float = REPORT_TOTAL_INERTIA_KG_M2) -> LoopMargins:
    """Crossover and phase margin of the PD on a rigid mass, in closed form.

    |L(jω)| = 1 ⇔ K_p²(1 + ω²τ_z²) = I²ω⁴(1 + ω²τ_p²): a cubic in x = ω², whose single positive
    root is taken (the left side grows like x, the right like x³, so there is exactly one).
    The phase of L is −180° + atan(ωτ_z) − atan(ωτ_p), so PM = atan(ω_cτ_z) − atan(ω_cτ_p).

    >>> m = loop_margins(design_servo_pd())
    >>> round(m.crossover_rad_per_s, 1), round(m.phase_margin_deg, 2)
    (224.9, 54.9)
    """
    inertia = _positive("inertia_kg_m2", inertia_kg_m2)
    kp, tz, tp = params.proportional_gain_Nm_per_rad, params.zero_time_constant_s, params.pole_time_constant_s
    # I²τ_p²·x³ + I²·x² − K_p²τ_z²·x − K_p² = 0
    coefficients = [inertia**2 * tp**2, inertia**2, -(kp**2) * tz**2, -(kp**2)]
    roots = np.roots(coefficients)
    positive = [r.real for r in roots if abs(r.imag) <= 1e-9 * max(1.0, abs(r)) and r.real > 0]
    if len(positive) != 1:  # pragma: no cover - excluded by Descartes' rule of signs
        raise InvalidParameterError(f"loop_margins: expected one crossover, found roots {roots!r}")
    wc = math.sqrt(positive[0])
    pm = math.degrees(math.atan(wc * tz) - math.atan(wc * tp))
    return LoopMargins(crossover_rad_per_s=wc, phase_margin_deg=pm)


def rule_of_thumb_phase_margin_deg(beta: float) -> float:
    """PM = asin((β − 1)/(β + 1)) in degrees: the rule-of-thumb tuning's margin at ω_c.

    >>> round(rule_of_thumb_phase_margin_deg(10.0), 2)
    54.9
    """
    b = _positive("beta", beta)
    return math.degrees(math.asin((b - 1.0) / (b + 1.0)))


def tustin_lead_lag(params: ServoPDParams, dt_s: float) -> tuple[float, float, float]:
    """Tustin (bilinear) discretisation of K_p(1 + sτ_z)/(1 + sτ_p) at period dt_s.

    With s = (2/T)(z − 1)/(z + 1)::

        u_k = b0·e_k + b1·e_{k−1} − a1·u_{k−1}
        b0 = K_p(1 + 2τ_z/T)/(1 + 2τ_p/T),  b1 = K_p(1 − 2τ_z/T)/(1 + 2τ_p/T),
        a1 = (1 − 2τ_p/T)/(1 + 2τ_p/T)

    Returns
    -------
    (b0, b1, a1) : tuple of float
    """
    T = _positive("dt_s", dt_s)
    kp, tz, tp = params.proportional_gain_Nm_per_rad, params.zero_time_constant_s, params.pole_time_constant_s
    den = 1.0 + 2.0 * tp / T
    return kp * (1.0 + 2.0 * tz / T) / den, kp * (1.0 - 2.0 * tz / T) / den, (1.0 - 2.0 * tp / T) / den


class ServoPD:
    """Discrete PD with derivative filter at the control rate (Tustin), with explicit state.

    ``step(error_rad) -> torque_Nm`` once per control period; ``reset()`` clears the memory.
    The DC gain is K_p exactly (Tustin maps s = 0 to z = 1).

    Parameters
    ----------
    params : ServoPDParams
    dt_s : float
        Control period, s (1 kHz: 0.001).
    torque_limit_Nm : float | None
        Symmetric clamp on the output (None: no clamp).

    Examples
    --------
    >>> pd = ServoPD(modified_servo_pd(), 0.001)
    >>> [round(pd.step(0.001), 6) for _ in range(3)]   # constant error: K_p·e, no kick
    [0.009, 0.009, 0.009]
    """

    def __init__(self, params: ServoPDParams, dt_s: float, torque_limit_Nm: float | None = None) -> None:
        self.params = params
        self.dt_s = float(dt_s)
        self.torque_limit_Nm = torque_limit_Nm
        self._b0, self._b1, self._a1 = tustin_lead_lag(params, dt_s)
        if torque_limit_Nm is not None:
            _positive("torque_limit_Nm", torque_limit_Nm)
        self.reset()

    def reset(self) -> None:
        """Forget the previous error and output."""
        self._e_prev = 0.0
        self._u_prev = 0.0
        self._started = False

    def step(self, error_rad: float) -> float:
        """Torque command in N·m for the load position error (reference − measured) in rad."""
        e = float(error_rad)
        if not self._started:
            # Start as if the error had been constant: no derivative kick on the first sample.
            self._e_prev = e
            self._u_prev = self.params.proportional_gain_Nm_per_rad * e
            self._started = True
        u = self._b0 * e + self._b1 * self._e_prev - self._a1 * self._u_prev
        self._e_prev = e
        self._u_prev = u
        if self.torque_limit_Nm is not None:
            u = min(max(u, -self.torque_limit_Nm), self.torque_limit_Nm)
        return u
