"""``cpa``: the inertia-driven controlled-passive-actuation run (report table 5.1, §5.2–5.3).

Phases (table 5.1; ``phase_index`` in brackets)::

    [0] 0–2 s    ratio initialisation: soft move from the start ratio up to ``init_peak_ratio``
                 and back down to 0, so that 0 is approached from positive ratios (the report's
                 failure: 0 commanded after the ratio came down from positive values, fig. 5.6)
    [1] 2–4 s    zero ratio
    [2] 4–10 s   zero ratio, flywheel spun to 350 rpm (36.65 rad/s) by the drive torque (drill)
    [3] 10 s –   motion: drill removed; the three control layers track the load profile
                 servo PD(+I) (see below) → torque abstraction (eq. 4.2) → ratio
                 controller (with the optional hysteresis compensator) → motor torque

Servo tuning (a deviation from the report, measured on the simulator)
---------------------------------------------------------------------
The report tuned the servo on its plant P = 1/(I_total·s²), I_total = 2.38e-3 kg·m² (eq. 4.8)
with an ideal ratio actuator. Through the torque abstraction the load behaves as its own
inertia (load disc + fixed hemisphere, 7.7e-4 kg·m² on the shipped rigs), and the real ratio
loop (≈100 rad/s) adds lag. The report's modified gains (K_p = 9) then cross over at ≈190 rad/s,
above the ratio loop, and on the simulator (hysteresis removed) the load limit-cycles at
≈50 rad/s with the servo torque saturated and ≈0.05 rad error. The default therefore designs
the PD by the same rules of thumb on the rig's load-side inertia, with an acceleration
feed-forward; ``servo_tuning="modified"`` reproduces the report's gains.

The validation target (tracking ≤ 2 mrad RMS with compensation and friction feed-forward, as built)
------------------------------------------------------------------------------------
Measured on ``as-built``, seed 0, with a compensator and friction fitted from encoder data of
minor-loops/sweep and spin-down runs (as ``dhcvt demo`` does) (``dhcvt acquire cpa --backend sim --option input_friction=F.json --option compensator=C.json``,
scored by ``ident.validation_metrics.cpa_metrics``); RMS/max of the load tracking error over
the 30 s motion phase, all of it controllable:

=============================================  ==========  =========
change (cumulative)                            RMS, mrad   max, mrad
=============================================  ==========  =========
before: servo 40 rad/s PD, ratio loop 100      5.09        17.7
reference logged from the first sample         4.07        15.7
servo crossover 80 rad/s                       2.23        10.0
ratio loop 150 rad/s in the motion phase       1.99        12.6
servo integral, τ_I = 0.1 s (the default)      1.71        9.4
=============================================  ==========  =========

(The same run without the compensator: zero-phase effective ratio 0.26, controllable motion
2 ms; see the last point below.)

* **Frame of the reference.** ``load_angle_ref_rad`` used to be in the controller's raw
  counter frame, while the metric (and the figures) measure the load from the first sample.
  The first load reading of the simulator is −1 count (read noise), so every logged error
  carried a constant −3.14 mrad. The plan now measures its angles from the first sample
  (``ControlledPlan.load_angle_from_start_rad``); the dynamics are unchanged.
* **Servo crossover 40 → 80 rad/s.** The error is a velocity disturbance: the true ratio
  misses the desired one by 0.03–0.06 (the mechanism's minor loops and stick-slip), i.e.
  ω_f·δr ≈ 1–2 rad/s at the load, which a PD on a double integrator turns into a position
  error ≈ √β·ω·d_v/ω_c²; doubling ω_c quarters it. With the other defaults: 70 rad/s 1.70,
  80: 1.71, 100: 1.93 mrad (60 with the ratio loop at 200 and no integral: 2.24).
* **Ratio loop 100 → 150 rad/s in the motion phase only.** After each reversal the motor
  has to wind the flex arm up against the stuck frame (LuGre stiction ≈0.2 N·m at the motor);
  the PID's integral does that, and a faster PID does it sooner. With the servo integral:
  100: 1.91, 150: 1.71, 200: 1.69 mrad. The initialisation and storage phases keep
  100 rad/s: on ``as-simulated`` a 200 rad/s ratio loop there leaves the load creeping at
  0.24 rad/s at zero ratio.
* **Integral action on the load error.** τ_I = 0.1 s: 1.71; 0.05 s: 1.75; 0.15 s: 1.73;
  None: 1.99 mrad. The torque abstraction already integrates τ_ad into r, so the
  loop is type 2 for a ratio offset; the servo integral makes it type 3 for the slow part of
  the mechanism's creep.
* **What is left** is a ±1-count hunting of the load (the loop integrates, the encoder is
  quantised: 3.14 mrad/count, ≈0.9 mrad RMS alone; the error is ≈1.5 mrad RMS even in the
  dwells). Tried and rejected: a dead band of ½ or 1 count on the servo error (2.4, 3.6
  mrad: the mechanism creeps out of it), β = 5 (2.2), D on the Kalman velocity estimate
  instead of the lead-lag (unstable: the ≈20 Hz estimator lags too much at 80 rad/s), a
  Coulomb feed-forward of 0.1–0.18 N·m in the ratio loop (measured with the 40 rad/s servo:
  the zero phase ends at r ≈ −0.04 instead of 0, the compensator having been fitted without
  it, and the motion fails at once; also when applied in the motion phase only).
* **Without the compensator** the report's failure stays: zero-phase ratio 0.26, and the
  load then runs at ≈9.5 rad/s when the motion starts, past 20 mrad within 2 ms. It does not
  recover: the mechanism's play (≈0.5 in ratio around 0) sits inside the position loop, so
  every reversal of the load lets it run at the stuck ratio while r_des crosses the play; the
  loop limit-cycles with an amplitude that grows with the ratio range it may use (±100 rad
  with the full ±3.5; ``motion_ratio_limit=0.5``: ±2.8 rad; with a 20 rad/s PD servo and no
  integral: ±0.21 rad). That is physics of the play, not something tuning removes.

The load reference is the load angle at 10 s plus a repeated second-order stroke (h_m = 4 rad
in t_m = 2 s, fig. 4.5, with ``dwell_s`` rests). During the motion phase an optional input
friction feed-forward (report §6.2 rec. 3) sets the drive torque from the flywheel velocity.

The friction feed-forward goes out as ``drive_torque_Nm`` (the input motor of report §6.2
rec. 3): the identified input friction T_in(ω_f) plus the power the load loses to its own
friction, T_out(ω_l)·ω_l/ω_f (``output_friction``).

Ratio feedback (option ``ratio_feedback``, report §6.2 rec. 1): the PI on the measured ratio
acts in the ratio phases 0–2 (designed on ``ratio_bandwidth_rad_per_s``) and holds in the motion
phase: there the servo's loop on the load position already integrates a ratio offset (through the
torque abstraction, eq. 4.2), and a second integrator on the same error inside it would only cost
phase; the correction learnt at zero ratio stays applied (bumpless at the motion start).

Plug-ins (options ``compensator`` and ``input_friction``): objects, or paths to a compensator
JSON (``hysteresis.load_compensator``) and a friction JSON (``dhcvt fit friction``, keys
``input.coulomb_torque_Nm`` and ``input.viscous_Nm_s_per_rad``).

Examples
--------
>>> plan = CPAPlan()
>>> plan.duration_s(), plan.command_columns()[:4]
(40.0, ('motor_angle_cmd_rad', 'ratio_desired', 'drive_torque_Nm', 'motor_torque_Nm'))
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dhcvt.acquisition.control import (
    CPA_FLYWHEEL_SPEED_RAD_PER_S,
    CoulombViscousFeedForward,
    RatioController,
    RatioControllerParams,
    StrokeProfile,
    TorqueAbstraction,
    TorqueAbstractionParams,
    modified_servo_pd,
)
from dhcvt.acquisition.control.servo import ServoPDParams, rule_of_thumb_pd
from dhcvt.acquisition.plans.base import (
    ControlledPlan,
    PlanOptions,
    check_nonnegative,
    check_positive,
    smoothstep_array,
)
from dhcvt.hysteresis.errors import InvalidParameterError


def load_compensator_object(spec: Any) -> Any:
    """A streaming hysteresis compensator from an object (returned as is) or a JSON path.

    The object must have ``step(desired_sphere_angle_rad) -> motor_angle_cmd_rad`` and
    ``reset()`` (see :mod:`acquisition.control.ratio_controller`).
    """
    if spec is None:
        return None
    if isinstance(spec, (str, Path)):
        from dhcvt import hysteresis
        loaded = hysteresis.load_compensator(spec)
        for attr in ("streaming", "compensator", "streaming_compensator"):
            factory = getattr(loaded, attr, None)
            if callable(factory) and not (hasattr(loaded, "step") and hasattr(loaded, "reset")):
                loaded = factory()
                break
        spec = loaded
    if not (callable(getattr(spec, "step", None)) and callable(getattr(spec, "reset", None))):
        raise InvalidParameterError(
            f"cpa option 'compensator': expected an object with step(desired_sphere_angle_rad) and reset() "
            f"or a compensator JSON path, got {type(spec).__name__}"
        )
    return spec


def read_friction_section(path: str | Path, section: str) -> tuple[float, float]:
    """(coulomb_torque_Nm, viscous_Nm_s_per_rad) of one section of a friction JSON.

    The document is the one ``dhcvt fit friction`` writes (sections ``input`` at the flywheel
    shaft, ``output`` at the load shaft, ``reconfiguration`` at the motor shaft).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidParameterError(f"{path}: cannot read friction JSON ({exc})") from exc
    part = doc.get(section) if isinstance(doc, dict) else None
    if not isinstance(part, dict):
        raise InvalidParameterError(
            f"{path}: key {section!r} missing or null; expected an object with coulomb_torque_Nm and "
            "viscous_Nm_s_per_rad (was that friction identified?)"
        )
    values = []
    for key in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad"):
        value = part.get(key)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise InvalidParameterError(f"{path}: key {section}.{key} missing or not a finite number, got {value!r}")
        values.append(max(float(value), 0.0))
    return values[0], values[1]


def load_input_friction(spec: Any, fraction: float = 1.0) -> Any:
    """An input-friction feed-forward from an object (as is) or a friction JSON path.

    The JSON (``dhcvt fit friction``) must hold ``input.coulomb_torque_Nm`` and
    ``input.viscous_Nm_s_per_rad``; they become a :class:`CoulombViscousFeedForward` offsetting
    ``fraction`` of the identified friction.
    """
    if spec is None:
        return None
    if isinstance(spec, (str, Path)):
        coulomb, viscous = read_friction_section(spec, "input")
        return CoulombViscousFeedForward(coulomb_torque_Nm=coulomb, viscous_Nm_s_per_rad=viscous, fraction=fraction)
    if not callable(getattr(spec, "torque_Nm", None)):
        raise InvalidParameterError(
            f"cpa option 'input_friction': expected an object with torque_Nm(flywheel_velocity_rad_per_s) "
            f"or a friction JSON path, got {type(spec).__name__}"
        )
    return spec


def load_output_friction(spec: Any, input_spec: Any = None, fraction: float = 1.0) -> Any:
    """The load-shaft friction model the input motor offsets (see ``CPAOptions.output_friction``).

    ``"auto"`` takes the ``output`` section of ``input_spec`` when that is a friction JSON path
    holding one, else None.
    """
    if spec is None:
        return None
    if isinstance(spec, str) and spec == "auto":
        if not isinstance(input_spec, (str, Path)):
            return None
        try:
            doc = json.loads(Path(input_spec).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return None  # load_input_friction reports the unreadable file
        if not (isinstance(doc, dict) and isinstance(doc.get("output"), dict)):
            return None
        spec = input_spec
    if isinstance(spec, (str, Path)):
        coulomb, viscous = read_friction_section(spec, "output")
        return CoulombViscousFeedForward(coulomb_torque_Nm=coulomb, viscous_Nm_s_per_rad=viscous, fraction=fraction)
    if not callable(getattr(spec, "torque_Nm", None)):
        raise InvalidParameterError(
            f"cpa option 'output_friction': expected an object with torque_Nm(load_velocity_rad_per_s), "
            f"a friction JSON path, 'auto' or None, got {type(spec).__name__}"
        )
    return spec


SERVO_TUNINGS = ("rig", "modified", "manual")


def _reconfiguration_friction(spec: Any) -> tuple[float, float] | None:
    if spec is None:
        return None
    if isinstance(spec, (str, Path)):
        text = str(spec)
        if "," in text and not Path(text).exists():
            parts = text.split(",")
            spec = tuple(float(x) for x in parts)
        else:
            return read_friction_section(text, "reconfiguration")
    values = tuple(float(x) for x in spec)
    if len(values) != 2 or not all(math.isfinite(v) and v >= 0 for v in values):
        raise InvalidParameterError(
            "cpa option 'reconfiguration_friction': expected a friction JSON path or "
            f"(coulomb_torque_Nm, viscous_Nm_s_per_rad) >= 0, got {spec!r}"
        )
    return values


def load_side_inertia_kg_m2(rig_params: Any) -> float:
    """Inertia the servo sees through the torque abstraction: load disc + fixed hemisphere, kg·m²."""
    dt = rig_params.drive_train
    return float(dt.load_inertia_kg_m2) + float(getattr(dt, "fixed_hemisphere_inertia_kg_m2", 0.0))


@dataclass(frozen=True)
class CPAOptions(PlanOptions):
    """Options of ``cpa`` (times from the plan start, s).

    Parameters
    ----------
    init_peak_ratio : float
        Highest ratio of the initialisation before coming down to 0 (dimensionless; 0: ramp
        straight to 0).
    spin_up_start_s : float
        Drill on (table 5.1: 4).
    motion_start_s : float
        Drill removed, motion phase starts (table 5.1: 10).
    motion_time_s : float
        Length of the motion phase, s.
    stroke_rad, stroke_time_s : float
        Load profile (fig. 4.5): stroke h_m (rad) and stroke time t_m (s); ``dwell_s`` rests
        between strokes.
    servo_tuning : {"rig", "modified", "manual"}
        ``"rig"`` (default): rules of thumb (eq. 2.6–2.8) at ``servo_crossover_rad_per_s`` with
        ``servo_beta`` on the rig's load-side inertia (load disc + fixed hemisphere).
        ``"modified"``: the report's modified tuning, K_p = 9, τ_z = 0.0141 s, β = 15 (eq. 4.14).
        ``"manual"``: ``servo_proportional_gain_Nm_per_rad``, ``servo_zero_time_constant_s``,
        ``servo_beta`` as given.
    servo_crossover_rad_per_s : float
        Servo crossover for ``"rig"`` tuning, rad/s (default 80; 40 in the first tuning, see the
        module notes for the measurements).
    servo_integral_time_s : float or None
        Integral action on the load error, τ_I in s: τ_ad gains K_p/τ_I·∫e dt (K_p of the
        servo), integrated only while τ_ad is not clamped in the direction of the error (no
        wind-up). None: PD only, as in the report. Default 0.1 s (zero at 10 rad/s, an eighth of
        the crossover).
    servo_proportional_gain_Nm_per_rad, servo_zero_time_constant_s, servo_beta : float
        Manual tuning (K_p in N·m/rad, τ_z in s, β); ``servo_beta`` is also used by ``"rig"``.
    servo_acceleration_feedforward : bool
        Add I·a_ref (load-side inertia times the profile's acceleration) to τ_ad.
    servo_torque_limit_Nm : float
        Clamp on the desired actuation torque τ_ad, N·m.
    max_ratio_rate_per_s : float
        Rate limit of the torque abstraction, 1/s.
    min_flywheel_speed_rad_per_s : float
        Below this the abstraction does not actuate, rad/s.
    input_friction : object or str or None
        Input-friction feed-forward (object with torque_Nm, or a friction JSON path).
    input_friction_fraction : float
        Share of a loaded friction JSON to offset (0…1).
    output_friction : object or str or None
        Output (load-shaft) friction the input motor also supplies, report §6.2 rec. 2–3: the
        power the load loses, T_out(ω_l)·ω_l, is fed in at the flywheel as the torque
        T_out(ω_l)·ω_l/ω_f. An object with ``torque_Nm(load_velocity_rad_per_s)``, a friction
        JSON path (its ``output`` section), ``"auto"`` (the ``output`` section of the
        ``input_friction`` JSON when it has one) or None (input friction only).
    reconfiguration_friction : str or tuple or None
        Friction feed-forward of the ratio controller at the motor shaft (Bonilla 2016): a
        friction JSON path (its ``reconfiguration`` section) or ``(coulomb_torque_Nm,
        viscous_Nm_s_per_rad)``; None: gravity feed-forward only.
    ratio_bandwidth_rad_per_s : float
        Design crossover of the ratio controller (motor PID, eq. 2.6–2.8 on the reflected
        inertia) during the initialisation and storage phases, rad/s (report §2.2.4: 100).
    motion_ratio_bandwidth_rad_per_s : float
        The same during the motion phase, rad/s (default 150); the controller is retuned at the
        motion start, keeping its integral and the compensator's state.
    ratio_beta, ratio_integral_factor : float
        β of the ratio controller's lead-lag and τ_i = ``ratio_integral_factor``·τ_z.
    motion_ratio_limit : float or None
        Bound on |r| that the torque abstraction may ask for in the motion phase (None: the
        rig's ratio range). The load profile needs |r| ≤ 2·h_m/(t_m·ω_f) ≈ 0.11 at 350 rpm.
    """

    init_time_s: float = 2.0
    init_peak_ratio: float = 1.0
    spin_up_start_s: float = 4.0
    motion_start_s: float = 10.0
    motion_time_s: float = 30.0
    flywheel_speed_rad_per_s: float = CPA_FLYWHEEL_SPEED_RAD_PER_S
    stroke_rad: float = 4.0
    stroke_time_s: float = 2.0
    dwell_s: float = 1.0
    servo_tuning: str = "rig"
    servo_crossover_rad_per_s: float = 80.0
    servo_proportional_gain_Nm_per_rad: float = 9.0
    servo_zero_time_constant_s: float = 0.0141
    servo_beta: float = 10.0
    servo_acceleration_feedforward: bool = True
    servo_torque_limit_Nm: float = 0.05
    max_ratio_rate_per_s: float = 2.0
    min_flywheel_speed_rad_per_s: float = 2.0
    compensator: Any = None
    input_friction: Any = None
    input_friction_fraction: float = 1.0
    output_friction: Any = "auto"
    reconfiguration_friction: Any = None
    servo_integral_time_s: float | None = 0.1
    motion_ratio_limit: float | None = None
    ratio_bandwidth_rad_per_s: float = 100.0
    motion_ratio_bandwidth_rad_per_s: float = 150.0
    ratio_beta: float = 10.0
    ratio_integral_factor: float = 2.0
    ratio_feedback: bool = False
    ratio_feedback_crossover_rad_per_s: float | None = None

    def __post_init__(self) -> None:
        check_positive("CPAOptions", init_time_s=self.init_time_s, motion_time_s=self.motion_time_s,
                       flywheel_speed_rad_per_s=self.flywheel_speed_rad_per_s, stroke_time_s=self.stroke_time_s,
                       servo_proportional_gain_Nm_per_rad=self.servo_proportional_gain_Nm_per_rad,
                       servo_zero_time_constant_s=self.servo_zero_time_constant_s, servo_beta=self.servo_beta,
                       servo_torque_limit_Nm=self.servo_torque_limit_Nm,
                       max_ratio_rate_per_s=self.max_ratio_rate_per_s,
                       min_flywheel_speed_rad_per_s=self.min_flywheel_speed_rad_per_s)
        check_nonnegative("CPAOptions", init_peak_ratio=self.init_peak_ratio, dwell_s=self.dwell_s,
                          input_friction_fraction=self.input_friction_fraction)
        if not (self.init_time_s <= self.spin_up_start_s <= self.motion_start_s):
            raise InvalidParameterError(
                "CPAOptions: need init_time_s <= spin_up_start_s <= motion_start_s, got "
                f"{self.init_time_s}, {self.spin_up_start_s}, {self.motion_start_s}"
            )
        if not math.isfinite(self.stroke_rad):
            raise InvalidParameterError(f"CPAOptions.stroke_rad must be finite, got {self.stroke_rad!r}")
        if self.servo_tuning not in SERVO_TUNINGS:
            raise InvalidParameterError(
                f"CPAOptions.servo_tuning must be one of {list(SERVO_TUNINGS)}, got {self.servo_tuning!r}"
            )
        check_positive("CPAOptions", servo_crossover_rad_per_s=self.servo_crossover_rad_per_s)
        if self.servo_beta <= 1.0:
            raise InvalidParameterError(f"CPAOptions.servo_beta must be > 1, got {self.servo_beta!r}")
        check_positive("CPAOptions", ratio_bandwidth_rad_per_s=self.ratio_bandwidth_rad_per_s,
                       motion_ratio_bandwidth_rad_per_s=self.motion_ratio_bandwidth_rad_per_s,
                       ratio_integral_factor=self.ratio_integral_factor)
        if self.ratio_beta <= 1.0:
            raise InvalidParameterError(f"CPAOptions.ratio_beta must be > 1, got {self.ratio_beta!r}")
        for name in ("servo_integral_time_s", "motion_ratio_limit"):
            value = getattr(self, name)
            if value is not None:
                check_positive("CPAOptions", **{name: value})
        if self.input_friction_fraction > 1.0:
            raise InvalidParameterError(
                f"CPAOptions.input_friction_fraction must be in [0, 1], got {self.input_friction_fraction!r}"
            )


class CPAPlan(ControlledPlan):
    """Inertia-driven CPA run of table 5.1 with the three control layers."""

    name = "cpa"
    options_class = CPAOptions
    extra_columns: ClassVar[tuple[str, ...]] = (
        "load_angle_ref_rad",
        "servo_torque_Nm",
        "flywheel_speed_target_rad_per_s",
        "compensator_enabled_flag",
    )

    def __init__(self, options: CPAOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        o = self.options
        self.compensator = load_compensator_object(o.compensator)
        self.input_friction = load_input_friction(o.input_friction, o.input_friction_fraction)
        self.output_friction = load_output_friction(o.output_friction, o.input_friction, o.input_friction_fraction)
        self.reconfiguration_friction = _reconfiguration_friction(o.reconfiguration_friction)
        self.profile = StrokeProfile(o.stroke_rad, o.stroke_time_s, o.dwell_s)
        if o.servo_tuning == "modified":
            self._servo_manual: ServoPDParams | None = modified_servo_pd()
        elif o.servo_tuning == "manual":
            self._servo_manual = modified_servo_pd(
                o.servo_proportional_gain_Nm_per_rad, o.servo_zero_time_constant_s, o.servo_beta
            )
        else:
            self._servo_manual = None

    def duration_s(self) -> float:
        return self.options.motion_start_s + self.options.motion_time_s

    def _motion_ratio_range(self) -> dict[str, float]:
        limit = self.options.motion_ratio_limit
        if limit is None:
            return {}
        lo = max(-float(limit), float(self.rig_params.ratio_min))
        hi = min(float(limit), float(self.rig_params.ratio_max))
        return {"ratio_min": lo, "ratio_max": hi}

    def _ratio_params(self, bandwidth_rad_per_s: float) -> RatioControllerParams:
        """Ratio-controller tuning (eq. 2.6–2.8 at the motor) at ``bandwidth_rad_per_s``."""
        o = self.options
        options: dict[str, float] = {}
        if self.reconfiguration_friction is not None:
            options = dict(zip(("coulomb_torque_Nm", "viscous_Nm_s_per_rad"), self.reconfiguration_friction, strict=True))
        return RatioControllerParams.from_rig(
            self.rig_params, bandwidth_rad_per_s=bandwidth_rad_per_s, beta=o.ratio_beta,
            integral_factor=o.ratio_integral_factor, **options,
        )

    def make_ratio_controller(self, params: Any) -> RatioController:
        self.rig_params = params
        return RatioController(
            self._ratio_params(self.options.ratio_bandwidth_rad_per_s),
            params.ratio_map,
            params.motor_to_sphere,
            self.dt_s,
            gravity_residual_torque_at_motor_Nm=params.reconfiguration.gravity_residual_torque_at_motor_Nm,
            compensator=self.compensator,
        )

    def on_start(self) -> None:
        o = self.options
        self.servo_inertia_kg_m2 = load_side_inertia_kg_m2(self.rig_params)
        if self._servo_manual is None:
            self.servo_params = rule_of_thumb_pd(o.servo_crossover_rad_per_s, self.servo_inertia_kg_m2, o.servo_beta)
        else:
            self.servo_params = self._servo_manual
        self.abstraction = TorqueAbstraction(
            TorqueAbstractionParams.from_rig(
                self.rig_params,
                max_ratio_rate_per_s=o.max_ratio_rate_per_s,
                min_flywheel_speed_rad_per_s=o.min_flywheel_speed_rad_per_s,
                **self._motion_ratio_range(),
            ),
            self.dt_s,
        )

    # -- set-point stream --------------------------------------------------------------------
    def plan_compensator(self) -> tuple[Any, Any]:
        return _compensator_document(self.options.compensator), self.compensator

    def plan_friction(self) -> tuple[Any, dict[str, Any]]:
        objects = {"input_friction": self.input_friction, "output_friction": self.output_friction}
        return _friction_document(self.input_friction, self.output_friction), objects

    def control_document(self) -> dict[str, Any]:
        from dhcvt.acquisition.plans.base import ratio_feedback_params
        from dhcvt.acquisition.target.documents import control_document

        o = self.options
        return control_document(
            self.rig_params,
            ratio_controller=self.controller.params,
            ratio_controller_motion=self._ratio_params(o.motion_ratio_bandwidth_rad_per_s),
            servo=self.servo_params,
            servo_integral_time_s=o.servo_integral_time_s,
            servo_acceleration_feedforward=o.servo_acceleration_feedforward,
            servo_inertia_kg_m2=self.servo_inertia_kg_m2,
            servo_torque_limit_Nm=o.servo_torque_limit_Nm,
            torque_abstraction=self.abstraction.params,
            input_friction_fraction=o.input_friction_fraction,
            min_flywheel_speed_rad_per_s=o.min_flywheel_speed_rad_per_s,
            interlock_limits=getattr(self, "interlock_limits", None),
            ratio_feedback=ratio_feedback_params(o, o.ratio_bandwidth_rad_per_s),
        )

    def setpoints(self, first_period: int, n_periods: int) -> np.ndarray:
        """The set-point block for periods ``first_period … first_period + n_periods − 1`` (every row
        written once, :meth:`fill_setpoints`)."""
        from dhcvt.acquisition.target.blocks import SETPOINT_DTYPE, setpoint_block

        if n_periods <= 0:
            return setpoint_block(first_period, n_periods)
        block = np.empty(int(n_periods), dtype=SETPOINT_DTYPE)
        t_s = np.arange(int(first_period), int(first_period) + int(n_periods), dtype=np.int64) * self.dt_s
        self._write_setpoints(block, int(first_period), t_s)
        return block

    def fill_setpoints(self, block: np.ndarray, t_s: np.ndarray) -> None:
        """Table 5.1 as set-points: ratio initialisation, zero ratio, spin-up, load-angle motion.

        Every field of every row is written (``period`` kept as the block's consecutive periods).
        """
        self._write_setpoints(block, int(block["period"][0]) if block.shape[0] else 0, t_s)

    def _write_setpoints(self, block: np.ndarray, first_period: int, t_s: np.ndarray) -> None:
        from dhcvt.acquisition.plans.setpoint_rows import write_phase_rows
        from dhcvt.acquisition.target.blocks import (
            DRIVE_FRICTION_FF,
            DRIVE_OFF,
            DRIVE_SPEED,
            FLAG_COMPENSATION,
            FLAG_MOTION_GAINS,
            FLAG_RATIO_FEEDBACK,
            MODE_LOAD_ANGLE,
            MODE_RATIO,
        )

        o = self.options
        n = t_s.shape[0]
        half = 0.5 * o.init_time_s
        peak = o.init_peak_ratio
        # t_s ascends (the block's periods are consecutive), so each phase is one run of rows of the
        # block: [0, a) first half of the initialisation, [a, b) second half, [b, c) zero ratio,
        # [c, d) spin-up, [d, n) motion (searchsorted counts the times < each boundary, as the masks
        # t < x)
        a, b, c, d = (int(i) for i in np.searchsorted(
            t_s, (half, o.init_time_s, o.spin_up_start_s, o.motion_start_s), side="left"))
        a = min(a, b)
        compensation = FLAG_COMPENSATION if self.compensator is not None else 0
        feedback = FLAG_RATIO_FEEDBACK if o.ratio_feedback else 0
        before, motion = compensation | feedback, compensation | FLAG_MOTION_GAINS
        # per phase: control mode, drive mode, flags, phase index; then the constant references
        # motor angle, ratio, blend, load angle, load acceleration, drive torque, flywheel speed
        phase_ints = np.array([
            (MODE_RATIO, DRIVE_OFF, before, 0),
            (MODE_RATIO, DRIVE_OFF, before, 0),
            (MODE_RATIO, DRIVE_OFF, before, 1),
            (MODE_RATIO, DRIVE_SPEED, before, 2),
            (MODE_LOAD_ANGLE, DRIVE_FRICTION_FF, motion, 3),
        ], dtype=np.int32)
        first_ratio = peak if half > 0 else 0.0
        phase_floats = np.array([
            (0.0, first_ratio, 1.0, 0.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, o.flywheel_speed_rad_per_s),
            (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
        ])
        varying: list[tuple[str, int, np.ndarray]] = []
        if half > 0:  # the soft initialisation: blend in the first half, the ratio back to 0 in the second
            varying.append(("ref_blend", 0, smoothstep_array(t_s[:a] / half)))
            varying.append(("ratio_ref", a, (1.0 - smoothstep_array((t_s[a:b] - half) / half)) * peak))
        if d < n:
            position, _, acceleration = self.profile.sample_array(t_s[d:] - o.motion_start_s)
            varying.append(("load_angle_ref_rad", d, position))
            varying.append(("load_accel_ref_rad_per_s2", d, acceleration))
        write_phase_rows(block, first_period, np.array([a, b, c, d, n]), phase_ints, phase_floats, varying)

    def extra_logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        flag = 0.0 if self.compensator is None else 1.0
        return [samples["load_angle_ref_rad"], samples["servo_torque_Nm"],
                setpoints["flywheel_speed_ref_rad_per_s"], np.full(samples.shape[0], flag)]


def _compensator_document(spec: Any) -> dict[str, Any] | None:
    """The compensator as a document (what UPLOAD sends): the JSON of a path, or the document of
    one of the hysteresis package's compensators; None for any other object (it can only run
    in process, on the target's Python step)."""
    if isinstance(spec, (str, Path)):
        try:
            return json.loads(Path(spec).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise InvalidParameterError(f"{spec}: cannot read compensator JSON ({exc})") from exc
    from dhcvt.hysteresis.inverse import Compensator
    from dhcvt.hysteresis.io import CompensatorDocument, _software_version

    if isinstance(spec, Compensator):
        inverse = spec.inverse
        doc = CompensatorDocument(
            model=inverse.forward, inverse=inverse, input_name="motor_angle_rad", input_unit="rad",
            output_name="sphere_angle_rad", output_unit="rad", valid_input_range=inverse.valid_input_range,
            fit_metrics=None, provenance={"sources": [], "software": "dhcvt", "software_version": _software_version(),
                                          "created_utc": "1970-01-01T00:00:00Z", "note": "in-memory compensator"},
        )
        return json.loads(json.dumps(doc.to_dict(), allow_nan=False))
    return None


def _friction_document(input_ff: Any, output_ff: Any) -> dict[str, Any] | None:
    """A friction document of the Coulomb-viscous feed-forwards (None if there is none)."""
    doc: dict[str, Any] = {}
    for section, ff in (("input", input_ff), ("output", output_ff)):
        if isinstance(ff, CoulombViscousFeedForward):
            doc[section] = {"coulomb_torque_Nm": ff.coulomb_torque_Nm, "viscous_Nm_s_per_rad": ff.viscous_Nm_s_per_rad,
                            "smoothing_velocity_rad_per_s": ff.smoothing_velocity_rad_per_s, "fraction": ff.fraction}
    return doc or None


@dataclass(frozen=True)
class CPASummary:
    """The report's CPA figures of merit, from a CPA log (encoders and commands only).

    Attributes
    ----------
    zero_ratio_measured_ratio : float
        Mean measured ratio ω_l/ω_f over the last 4 s of the storage phase (report eq. 5.2:
        12/40 = 0.3 as built; 0 on an ideal rig).
    storage_load_travel_rad : float
        How far the load turned while the flywheel was spun up at zero ratio, rad (fig. 5.7).
    flywheel_speed_at_motion_start_rad_per_s : float
        Estimated flywheel speed when the drill was removed, rad/s (350 rpm = 36.65).
    drain_time_s : float
        Time from the drill's removal until the flywheel fell below 5 % of that speed, s
        (report: ≈1.5 s as built); the motion time if it never did.
    motion_duration_s : float
        Time from the motion start until the load tracking error first exceeded
        ``error_limit_rad`` (the whole motion phase if it never did), s (report §4.7: ≈25 s).
    max_tracking_error_rad : float
        Largest |reference − load angle| over ``motion_duration_s``, rad.
    error_limit_rad : float
        The tracking-error bound used, rad.
    """

    zero_ratio_measured_ratio: float
    storage_load_travel_rad: float
    flywheel_speed_at_motion_start_rad_per_s: float
    drain_time_s: float
    motion_duration_s: float
    max_tracking_error_rad: float
    error_limit_rad: float

    def to_dict(self) -> dict[str, float]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CPASummary:
        return cls(**d)


def summarize_cpa(
    frame: Any,
    options: CPAOptions | None = None,
    *,
    load_counts_per_rev: int = 2000,
    load_counter_bits: int | None = 32,
    error_limit_rad: float = 0.1,
) -> CPASummary:
    """Figures of merit of a CPA run from its log (a DataFrame with the CPA plan's columns).

    Uses only what a real rig records (counters and logged commands/estimates), not ``truth_``.
    """
    import numpy as np

    from dhcvt.ident.encoder import counts_to_angle_rad

    o = CPAOptions() if options is None else options
    t = frame["t_s"].to_numpy(dtype=float)
    t = t - t[0]
    load = counts_to_angle_rad(frame["load_counts"].to_numpy(), load_counts_per_rev, load_counter_bits)
    load = load - load[0]  # the plan logs its reference from the first sample (ControlledPlan)
    ratio = frame["ratio_measured"].to_numpy(dtype=float)
    wf = frame["flywheel_velocity_est_rad_per_s"].to_numpy(dtype=float)
    ref = frame["load_angle_ref_rad"].to_numpy(dtype=float)
    storage = (t >= o.motion_start_s - 4.0) & (t < o.motion_start_s)
    i_spin = int(np.searchsorted(t, o.spin_up_start_s))
    i_motion = int(np.searchsorted(t, o.motion_start_s))
    if i_motion >= len(t):
        raise InvalidParameterError(f"summarize_cpa: the log ends at {t[-1]:.3f} s, before the motion start")
    w0 = float(wf[i_motion])
    after = np.nonzero(np.abs(wf[i_motion:]) < 0.05 * abs(w0))[0]
    drain = float(t[i_motion + after[0]] - t[i_motion]) if after.size else float(t[-1] - t[i_motion])
    error = np.abs(ref[i_motion:] - load[i_motion:])
    bad = np.nonzero(error > error_limit_rad)[0]
    n_ok = int(bad[0]) if bad.size else error.size
    duration = float(t[i_motion + n_ok - 1] - t[i_motion]) if n_ok else 0.0
    return CPASummary(
        zero_ratio_measured_ratio=float(ratio[storage].mean()) if storage.any() else 0.0,
        storage_load_travel_rad=float(load[i_motion] - load[i_spin]),
        flywheel_speed_at_motion_start_rad_per_s=w0,
        drain_time_s=drain,
        motion_duration_s=duration,
        max_tracking_error_rad=float(error[:n_ok].max()) if n_ok else float(error[0]),
        error_limit_rad=float(error_limit_rad),
    )


def run_cpa(rig: Any, out_dir: str | Path | None = None, *, progress: bool = False, **options: Any) -> tuple[Any, CPASummary]:
    """Run the CPA plan of table 5.1 on ``rig`` and summarise it.

    With ``out_dir`` the run goes through :func:`acquisition.run_loop.run_plan` (interlocks,
    crash-safe dataset) and the first item returned is its ``RunResult``; without, through the
    in-memory :func:`acquisition.plans.driver.drive_plan` and the first item is the log
    (DataFrame). Options are those of :class:`CPAOptions`.
    """
    from dhcvt.acquisition.plans.driver import drive_plan

    plan = CPAPlan(CPAOptions.from_options(**options))
    spec = rig.encoders["load"]
    if out_dir is None:
        frame = drive_plan(rig, plan)
        result: Any = frame
    else:
        from dhcvt.acquisition.run_loop import run_plan
        from dhcvt.datasets.dataset import read_dataset

        result = run_plan(rig, plan, out_dir, progress=progress)
        frame = read_dataset(out_dir, allow_incomplete=True).data
    summary = summarize_cpa(frame, plan.options, load_counts_per_rev=spec.counts_per_rev,
                            load_counter_bits=spec.counter_bits)
    return result, summary
