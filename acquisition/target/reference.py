"""The target's per-period control step in plain Python: the definition the compiled step follows.

One period, given the raw counters at its start and its set-point row
(:mod:`acquisition.target.blocks`)::

    encoders      θ, ω of flywheel, load, motor      (EncoderTriple: unwrap + causal Kalman filter)
    period 0      capture θ_f0, θ_l0, θ_m0, r_start = r(φ₀ + θ_m0/N); compensator virgin at θ_m0
    mode          HOLD:        θ_cmd = θ_hold                      → ratio controller (track)
                  MOTOR_ANGLE: θ_cmd = (1 − b)·θ_m0 + b·θ_ref       → ratio controller (track)
                  RATIO:       r = (1 − b)·r_start + b·r_ref        → ratio controller (step)
                  LOAD_ANGLE:  e = origin + ref − (θ_l − θ_l0);
                               τ = PD(e) + ∫ + I·a_ref, clamped     (servo, eq. 2.5)
                               r = abstraction(τ, ω_f)              (eq. 4.2)
                                                                    → ratio controller (step)
                  (ratio and load-angle modes, with a ``ratio_feedback`` section:
                   φ_cmd = φ_des + Δφ, the PI on r_m = ω_l/ω_f of acquisition.control.ratio_feedback,
                   acting only with FLAG_RATIO_FEEDBACK and |ω_f| ≥ ω_min, else holding)
    drive         OFF 0 | TORQUE τ_ref | SPEED drill PI(ω_ref, ω_f) | FRICTION_FF
                  f·(F_c tanh(ω_f/v_s) + b ω_f) + [|ω_f| ≥ ω_min] τ_out(ω_l)·ω_l/ω_f; clamp ±τ_max
    interlocks    nominal sphere estimate outside the end stops, ω_f above the overspeed
                  limit, a non-finite command → safe state (HOLD at θ_m with the safe torque
                  bound, drive off) from the next period on

The layers are the host-side classes of :mod:`acquisition.control` (servo, torque abstraction,
ratio controller, drill, encoders), driven exactly as the plans drove them when they ran on the
host; so this step *is* the control the report describes. It is the one readable definition: the
one compiled form (``c/dhcvt_target.c``, configured at run time from a packed layout,
:mod:`acquisition.target.cstep`) follows it operation by operation and is tested against it, output
by output, on recorded runs of every mode and every compensator family.

This step accepts any compensator or friction object with the hook's shape (``step``/``reset``,
``torque_Nm``), also ones with no layout form: the simulator target runs it for those, and when no
C compiler is available.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from dhcvt.acquisition.control import (
    EncoderChannel,
    FlywheelDrive,
    FlywheelDriveParams,
    RatioController,
)
from dhcvt.acquisition.control.encoders import EncoderTriple
from dhcvt.acquisition.control.ratio_controller import _accepts_argument
from dhcvt.acquisition.control.servo import ServoPD, ServoPDParams
from dhcvt.acquisition.control.torque_abstraction import TorqueAbstraction, TorqueAbstractionParams
from dhcvt.acquisition.rig import EncoderSpec
from dhcvt.acquisition.target.blocks import (
    DRIVE_FRICTION_FF,
    DRIVE_SPEED,
    DRIVE_TORQUE,
    FLAG_COMPENSATION,
    FLAG_MOTION_GAINS,
    FLAG_RATIO_FEEDBACK,
    MODE_HOLD,
    MODE_MOTOR_ANGLE,
    MODE_RATIO,
    SAMPLE_DTYPE,
    STATUS_ACTUATING,
    STATUS_COMP_CLAMPED,
    STATUS_SAFE,
    STATUS_SATURATED,
)
from dhcvt.acquisition.target.documents import (
    friction_feedforwards,
    ratio_feedback_from_doc,
    ratio_params_from_doc,
)
from dhcvt.acquisition.target.executor import TargetDocuments
from dhcvt.ident.kinematics import MotorToSphere, RatioMap

#: Below this flywheel speed the measured ratio ω_l/ω_f is reported as 0 (rad/s; plans/base.py).
MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S = 2.0


#: Fault codes of the target (also the compiled step's ``CI_FAULT``).
FAULT_NONE, FAULT_NON_FINITE, FAULT_END_STOP, FAULT_OVERSPEED, FAULT_EXTERNAL, FAULT_PHYSICS = range(6)


def fault_text(code: int, value: float, motor_angle_rad: float, control: Mapping[str, Any], period: int) -> str:
    """The reason of a target-side interlock trip, named as the host's interlocks name theirs."""
    il = control["interlocks"]
    if code == FAULT_END_STOP:
        lo, hi = il["sphere_angle_min_rad"], il["sphere_angle_max_rad"]
        side, stop = ("lower", lo) if value < lo else ("upper", hi)
        return (f"interlock end_stop: estimated sphere angle {math.degrees(value):.2f}° beyond the {side} end stop "
                f"{math.degrees(stop):.2f}° (motor angle {motor_angle_rad:.3f} rad, target period {period})")
    if code == FAULT_OVERSPEED:
        return (f"interlock overspeed: flywheel speed {value:.2f} rad/s above the limit "
                f"{il['max_flywheel_speed_rad_per_s']:.2f} rad/s (target period {period})")
    if code == FAULT_NON_FINITE:
        return f"interlock non_finite: a command became non-finite (motor torque {value!r} N·m, target period {period})"
    return f"safe state (fault {code}, target period {period})"


def gravity_feedforward(doc: dict[str, Any] | None):
    """τ_ff(φ) = −(−m·g·L·cos φ + k_gc·L_gc²·(φ_gc − φ))/N at the motor, or None (Bonilla 2016)."""
    if doc is None:
        return None
    m_g_L, kL, phi_gc, N = doc["m_g_L_Nm"], doc["k_L2_Nm_per_rad"], doc["neutral_sphere_angle_rad"], doc["reduction"]

    def residual(phi: float) -> float:
        return -(-m_g_L * math.cos(phi) + kL * (phi_gc - phi)) / N

    return residual


def compensator_from_documents(documents: TargetDocuments) -> Any:
    """The streaming compensator of the compensator document (None without one)."""
    obj = documents.objects.get("compensator")
    if obj is not None:
        return obj
    if documents.compensator is None:
        return None
    from dhcvt.hysteresis.io import document_from_dict

    return document_from_dict(dict(documents.compensator), where="<uploaded compensator>").compensator()


class ReferenceControl:
    """The control step of the module docstring, one period per :meth:`step`.

    Parameters
    ----------
    documents : TargetDocuments
        ``documents.objects`` may hold ``compensator``, ``input_friction``, ``output_friction``
        objects that replace what the documents would build (any object of the hook's shape).
    """

    def __init__(self, documents: TargetDocuments) -> None:
        c = documents.control
        self.documents = documents
        dt = self.dt_s = float(c["period_s"])
        specs = {name: EncoderSpec(int(e["counts_per_rev"]), int(e["counter_bits"])) for name, e in c["encoders"].items()}
        channels = [EncoderChannel(specs[n], dt) for n in ("flywheel", "load", "motor")]
        self.encoders = EncoderTriple(*channels)
        self.ratio_map = RatioMap(c["ratio_map"]["planetary_constant"], c["ratio_map"]["fixed_ratio"])
        m2s = c["motor_to_sphere"]
        self.motor_to_sphere = MotorToSphere(m2s["reduction"], m2s["sphere_angle_at_motor_zero_rad"])
        self.params_normal = ratio_params_from_doc(c["ratio_controller"])
        self.params_motion = ratio_params_from_doc(c["ratio_controller_motion"])
        self.compensator = compensator_from_documents(documents)
        self.controller = RatioController(
            self.params_normal, self.ratio_map, self.motor_to_sphere, dt,
            gravity_residual_torque_at_motor_Nm=gravity_feedforward(c.get("gravity")),
            compensator=self.compensator,
            feedback=ratio_feedback_from_doc(c.get("ratio_feedback")),
        )
        # the hook is driven here (compensation can be switched per period), not by step_values
        self.controller.compensator = None
        s = c.get("servo")
        self.servo_doc: Any = s  # the control document's servo table (None without one)
        if s is not None:
            self.servo_params = ServoPDParams(s["proportional_gain_Nm_per_rad"], s["zero_time_constant_s"], s["pole_time_constant_s"])
            self.servo = ServoPD(self.servo_params, dt, torque_limit_Nm=None)
        self.abstraction = TorqueAbstraction(TorqueAbstractionParams(**c["torque_abstraction"]), dt)
        self.drive_limit_Nm = float(c["drive_torque_limit_Nm"])
        self.drill = FlywheelDrive(FlywheelDriveParams(**c["drive"]), dt)
        ff = c["friction_feedforward"]
        self.min_flywheel_speed = float(ff["min_flywheel_speed_rad_per_s"])
        fraction = float(ff["input_fraction"])
        self.input_friction, self.output_friction = friction_feedforwards(documents, fraction)
        il = c["interlocks"]
        self.sphere_min, self.sphere_max = float(il["sphere_angle_min_rad"]), float(il["sphere_angle_max_rad"])
        self.max_speed = float(il["max_flywheel_speed_rad_per_s"])
        self.safe_torque_Nm = float(il["safe_motor_torque_limit_Nm"])
        self.reset()

    def reset(self) -> None:
        """Back to before period 0."""
        self.encoders.reset()
        self.started = False
        self.prev_mode = -1
        self.hold_angle_rad = 0.0
        self.load_origin_rad = 0.0
        self.servo_integral_Nm = 0.0
        self.safe = False
        self.comp_clamped_prev = False
        self.fault: str | None = None
        self.drill.reset()
        self.abstraction.reset(0.0)
        if self.servo_doc is not None:
            self.servo.reset()

    def enter_safe_state(self, reason: str) -> None:
        if not self.safe:
            self.safe = True
            self.fault = reason
            self.hold_angle_rad = getattr(self, "motor_angle_rad", 0.0)

    def step(self, sp: Any, flywheel_counts: int, load_counts: int, motor_counts: int) -> tuple:
        """One period; ``sp`` is a set-point row. Returns the sample row's values (SAMPLE_DTYPE
        order, without the truth channels)."""
        th_f, w_f, th_l, w_l, th_m, w_m = self.encoders.update(int(flywheel_counts), int(load_counts), int(motor_counts))
        self.motor_angle_rad = th_m
        ctl = self.controller
        if not self.started:
            self.started = True
            self.th_f0, self.th_l0, self.th_m0 = th_f, th_l, th_m
            self.r_start = float(self.ratio_map.ratio(self.motor_to_sphere.sphere_angle_rad(th_m)))
            ctl.reset(th_m)
            comp = self.compensator
            if comp is not None:  # virgin at the resting motor angle (RatioController.reset)
                if _accepts_argument(comp.reset):
                    comp.reset(float(th_m))
                else:
                    comp.reset()
        load_from_start = th_l - self.th_l0
        mode, drive_mode, flags = int(sp["control_mode"]), int(sp["drive_mode"]), int(sp["flags"])
        status = 0
        if self.safe:
            mode, drive_mode, flags = MODE_HOLD, 0, 0
            status |= STATUS_SAFE
        entering = mode != self.prev_mode
        self.prev_mode = mode
        params = self.params_motion if flags & FLAG_MOTION_GAINS else self.params_normal
        if ctl.params is not params:
            ctl.retune(params)
        comp = self.compensator if flags & FLAG_COMPENSATION else None
        load_ref = load_from_start
        servo_tau = 0.0
        clamped = False
        if mode == MODE_HOLD:
            if entering and not self.safe:
                self.hold_angle_rad = th_m
            out = ctl.track_values(self.hold_angle_rad, th_m)
        elif mode == MODE_MOTOR_ANGLE:
            b = float(sp["ref_blend"])
            ref = float(sp["motor_angle_ref_rad"])
            cmd = ref if b == 1.0 else (1.0 - b) * self.th_m0 + b * ref
            out = ctl.track_values(cmd, th_m)
        else:
            if mode == MODE_RATIO:
                b = float(sp["ref_blend"])
                ref = float(sp["ratio_ref"])
                r = ref if b == 1.0 else (1.0 - b) * self.r_start + b * ref
            else:  # MODE_LOAD_ANGLE: the CPA motion chain
                s = self.servo_doc
                if entering:
                    self.load_origin_rad = load_from_start
                    self.servo.reset()
                    self.abstraction.reset(0.0)
                    self.servo_integral_Nm = 0.0
                load_ref = self.load_origin_rad + float(sp["load_angle_ref_rad"])
                error = load_ref - (th_l - self.th_l0)
                tau = self.servo.step(error) + self.servo_integral_Nm
                if s["acceleration_feedforward"]:
                    tau += s["inertia_kg_m2"] * float(sp["load_accel_ref_rad_per_s2"])
                limit = s["torque_limit_Nm"]
                ti = s["integral_time_s"]
                if ti is not None and not (abs(tau) >= limit and error * tau > 0):
                    self.servo_integral_Nm += s["proportional_gain_Nm_per_rad"] * error * self.dt_s / ti
                tau = min(max(tau, -limit), limit)
                servo_tau = tau
                r = self.abstraction.step(tau, w_f)
                if self.abstraction.actuating:
                    status |= STATUS_ACTUATING
            # RatioController.step_values with the hook driven here
            p = ctl.params
            lo, hi = p.ratio_min, p.ratio_max
            r = float(r)
            r = lo if lo > r else r
            r = hi if hi < r else r
            phi = float(self.ratio_map.sphere_angle_rad(r))
            if ctl.feedback is not None:
                # anti-windup: hold while the compensator clamped its command (last period)
                phi = ctl.sphere_angle_command_rad(
                    phi, w_f, w_l, feedback_active=bool(flags & FLAG_RATIO_FEEDBACK) and not self.comp_clamped_prev)
            if comp is not None:
                cmd = float(comp.step(phi))
                clamped = bool(getattr(comp, "clamped", False))
            else:
                cmd = float(self.motor_to_sphere.motor_angle_rad(phi))
            self.comp_clamped_prev = clamped
            out = ctl.track_values(cmd, th_m, sphere_angle_desired_rad=phi, ratio_desired=r)
        motor_tau, motor_cmd, _, ratio_desired, _, saturated = out
        if self.safe:
            bound = self.safe_torque_Nm
            motor_tau = -bound if -bound > motor_tau else motor_tau
            motor_tau = bound if bound < motor_tau else motor_tau
        if saturated:
            status |= STATUS_SATURATED
        if clamped:
            status |= STATUS_COMP_CLAMPED
        # drive
        drive = 0.0
        if drive_mode == DRIVE_TORQUE:
            drive = float(sp["drive_torque_Nm"])
        elif drive_mode == DRIVE_SPEED:
            target = float(sp["flywheel_speed_ref_rad_per_s"])
            drive = 0.0 if target == 0.0 else self.drill.torque_Nm(target, w_f)
        elif drive_mode == DRIVE_FRICTION_FF:
            if self.input_friction is not None:
                drive = float(self.input_friction.torque_Nm(w_f))
            if self.output_friction is not None and abs(w_f) >= self.min_flywheel_speed:
                drive += float(self.output_friction.torque_Nm(w_l)) * w_l / w_f
        limit = self.drive_limit_Nm
        drive = -limit if -limit > drive else drive
        drive = limit if limit < drive else drive
        measured = 0.0 if abs(w_f) < MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S else w_l / w_f
        # target-side interlocks (act from the next period on)
        if not self.safe:
            phi_est = self.motor_to_sphere.sphere_angle_at_motor_zero_rad + th_m / self.motor_to_sphere.reduction
            code, value = 0, 0.0
            if not (math.isfinite(motor_tau) and math.isfinite(drive) and math.isfinite(motor_cmd)):
                code, value = FAULT_NON_FINITE, motor_tau
            elif not (self.sphere_min <= phi_est <= self.sphere_max):
                code, value = FAULT_END_STOP, phi_est
            elif abs(w_f) > self.max_speed:
                code, value = FAULT_OVERSPEED, w_f
            if code:
                self.enter_safe_state(fault_text(code, value, th_m, self.documents.control, int(sp["period"])))
        return (
            int(sp["period"]), int(flywheel_counts), int(load_counts), int(motor_counts),
            mode, drive_mode, int(sp["phase_index"]), status,
            motor_tau, drive, motor_cmd, ratio_desired, load_ref, servo_tau,
            w_f, w_l, w_m, th_m, load_from_start, measured,
        )


def run_recorded(documents: TargetDocuments, setpoints: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The reference step over recorded inputs: set-points and raw counters, shape (n, 3).

    Returns a sample block (truth channels NaN): what the target would have commanded.
    """
    ctl = ReferenceControl(documents)
    out = np.zeros(setpoints.shape[0], dtype=SAMPLE_DTYPE)
    n_fields = 20
    names = SAMPLE_DTYPE.names or ()
    for name in names[n_fields:]:
        out[name] = np.nan
    for k in range(setpoints.shape[0]):
        row = ctl.step(setpoints[k], int(counts[k, 0]), int(counts[k, 1]), int(counts[k, 2]))
        for i in range(n_fields):
            out[names[i]][k] = row[i]
    return out
