"""The control parameter document: everything the target needs to run the control layers.

Built on the host from the rig parameters and a plan's tuning (:func:`control_document`), sent to
the target once (UPLOAD), and read back there (:func:`ControlConstants.from_documents`). It holds
numbers only, each with its unit in the key, so a C target can read it too:

``period_s``; ``encoders`` (counts per rev, counter bits); ``ratio_map`` (X, r_fr of eq. 5.1);
``motor_to_sphere`` (φ₀, reduction, appendix A.2); ``gravity`` (the gravity-compensator residual
at the motor, Bonilla 2016: τ_ff = −(−m·g·L·cos φ + k_gc·L_gc²·(φ_gc − φ))/N, its four constants,
or null); ``ratio_controller`` and ``ratio_controller_motion`` (the PID at the motor, report
eq. 2.6–2.8 at ≈100 rad/s; an infinite integral time is written null); ``servo`` (the load PD,
eq. 2.5, its integral and acceleration feed-forward, or null); ``torque_abstraction`` (eq. 4.2);
``ratio_feedback`` (the PI on the measured ratio that corrects the desired sphere angle before
the compensator, report §6.2 rec. 1: its gains, correction limit and minimum flywheel speed,
:mod:`acquisition.control.ratio_feedback`; null, the default: no feedback, switched on per period
by ``FLAG_RATIO_FEEDBACK``); ``drive`` (the drill's PI, :mod:`acquisition.control.drive`) and ``drive_torque_limit_Nm``;
``friction_feedforward`` (fraction of the input friction the input motor offsets, and the
flywheel speed below which the load-side term is off); ``interlocks`` (end stops of the nominal
sphere-angle estimate, overspeed, and the motor torque bound of the safe state).
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

from dhcvt.acquisition.control.drive import FlywheelDriveParams
from dhcvt.acquisition.control.ratio_controller import RatioControllerParams
from dhcvt.acquisition.control.ratio_feedback import RatioFeedbackParams
from dhcvt.acquisition.control.servo import ServoPDParams
from dhcvt.acquisition.control.torque_abstraction import TorqueAbstractionParams
from dhcvt.acquisition.target.blocks import BlockError
from dhcvt.acquisition.target.executor import CONTROL_DOCUMENT_FORMAT, CONTROL_DOCUMENT_VERSION

#: Fraction of the motor torque limit the safe state holds the motor with.
SAFE_MOTOR_TORQUE_FRACTION = 0.5


def ratio_params_to_doc(params: RatioControllerParams) -> dict[str, Any]:
    d = asdict(params)
    if math.isinf(d["integral_time_constant_s"]):
        d["integral_time_constant_s"] = None
    return d


def ratio_params_from_doc(d: dict[str, Any]) -> RatioControllerParams:
    d = dict(d)
    if d.get("integral_time_constant_s") is None:
        d["integral_time_constant_s"] = math.inf
    try:
        return RatioControllerParams(**d)
    except (TypeError, ValueError) as exc:
        raise BlockError(f"control document: ratio_controller: {exc}") from None


def ratio_feedback_from_doc(d: Any) -> RatioFeedbackParams | None:
    """The ``ratio_feedback`` section of a control document (None: absent or null)."""
    if d is None:
        return None
    if not isinstance(d, dict):
        raise BlockError(f"control document: ratio_feedback: expected an object or null, got {type(d).__name__}")
    try:
        return RatioFeedbackParams(**d)
    except (TypeError, ValueError) as exc:
        raise BlockError(f"control document: ratio_feedback: {exc}") from None


def control_document(
    rig_params: Any,
    *,
    ratio_controller: RatioControllerParams | None = None,
    ratio_controller_motion: RatioControllerParams | None = None,
    servo: ServoPDParams | None = None,
    servo_integral_time_s: float | None = None,
    servo_acceleration_feedforward: bool = True,
    servo_inertia_kg_m2: float = 0.0,
    servo_torque_limit_Nm: float = 0.05,
    torque_abstraction: TorqueAbstractionParams | None = None,
    input_friction_fraction: float = 1.0,
    min_flywheel_speed_rad_per_s: float = 2.0,
    drive_torque_limit_Nm: float | None = None,
    interlock_limits: Any = None,
    ratio_feedback: RatioFeedbackParams | None = None,
) -> dict[str, Any]:
    """The control document for ``rig_params`` (a ``RigParams``) and a plan's tuning.

    Defaults are those the plans used on the host: the ratio controller of
    ``RatioControllerParams.from_rig`` (also for the motion phase), no servo, the drill of
    ``FlywheelDriveParams`` at the rig's drive torque limit, and the interlock limits of
    ``InterlockLimits.from_rig_params``; no ratio feedback (``ratio_feedback`` None).
    """
    from dhcvt.acquisition.interlocks import InterlockLimits

    dt = float(rig_params.control_period_s)
    rc = RatioControllerParams.from_rig(rig_params) if ratio_controller is None else ratio_controller
    rcm = rc if ratio_controller_motion is None else ratio_controller_motion
    limit = float(getattr(rig_params, "drive_torque_limit_Nm", 0.5)) if drive_torque_limit_Nm is None else float(drive_torque_limit_Nm)
    rec = rig_params.reconfiguration
    kL = rec.gravity_compensator_stiffness_N_per_m * rec.gravity_compensator_arm_m**2
    m_g_L = rec.frame_mass_kg * rec.gravity_m_per_s2 * rec.lever_length_m
    lim = InterlockLimits.from_rig_params(rig_params) if interlock_limits is None else interlock_limits
    if torque_abstraction is None:
        torque_abstraction = TorqueAbstractionParams.from_rig(rig_params)
    doc: dict[str, Any] = {
        "format": CONTROL_DOCUMENT_FORMAT,
        "version": CONTROL_DOCUMENT_VERSION,
        "period_s": dt,
        "encoders": {name: {"counts_per_rev": int(spec.counts_per_rev), "counter_bits": int(spec.counter_bits)}
                     for name, spec in rig_params.encoders.items()},
        "ratio_map": {"planetary_constant": float(rig_params.ratio_map.planetary_constant),
                      "fixed_ratio": float(rig_params.ratio_map.fixed_ratio)},
        "motor_to_sphere": {"sphere_angle_at_motor_zero_rad": float(rig_params.motor_to_sphere.sphere_angle_at_motor_zero_rad),
                            "reduction": float(rig_params.motor_to_sphere.reduction)},
        "gravity": {"m_g_L_Nm": float(m_g_L), "k_L2_Nm_per_rad": float(kL),
                    "neutral_sphere_angle_rad": float(rec.compensator_neutral_sphere_angle_rad()),
                    "reduction": float(rec.reduction())},
        "ratio_controller": ratio_params_to_doc(rc),
        "ratio_controller_motion": ratio_params_to_doc(rcm),
        "ratio_feedback": None if ratio_feedback is None else ratio_feedback.to_dict(),
        "servo": None if servo is None else {
            "proportional_gain_Nm_per_rad": float(servo.proportional_gain_Nm_per_rad),
            "zero_time_constant_s": float(servo.zero_time_constant_s),
            "pole_time_constant_s": float(servo.pole_time_constant_s),
            "integral_time_s": None if servo_integral_time_s is None else float(servo_integral_time_s),
            "acceleration_feedforward": bool(servo_acceleration_feedforward),
            "inertia_kg_m2": float(servo_inertia_kg_m2),
            "torque_limit_Nm": float(servo_torque_limit_Nm),
        },
        "torque_abstraction": asdict(torque_abstraction),
        "drive": asdict(FlywheelDriveParams(torque_limit_Nm=limit)),
        "drive_torque_limit_Nm": limit,
        "friction_feedforward": {"input_fraction": float(input_friction_fraction),
                                 "min_flywheel_speed_rad_per_s": float(min_flywheel_speed_rad_per_s)},
        "interlocks": {"sphere_angle_min_rad": float(lim.sphere_angle_min_rad),
                       "sphere_angle_max_rad": float(lim.sphere_angle_max_rad),
                       "max_flywheel_speed_rad_per_s": float(lim.max_flywheel_speed_rad_per_s),
                       "motor_torque_limit_Nm": float(lim.motor_torque_limit_Nm),
                       "safe_motor_torque_limit_Nm": SAFE_MOTOR_TORQUE_FRACTION * float(rc.motor_torque_limit_Nm)},
    }
    return doc


def friction_section(doc: Any, section: str) -> tuple[float, float] | None:
    """(coulomb_torque_Nm, viscous_Nm_s_per_rad) of a friction document's section, or None."""
    if doc is None:
        return None
    part = doc.get(section) if isinstance(doc, dict) else None
    if part is None:
        return None
    try:
        c, v = float(part["coulomb_torque_Nm"]), float(part["viscous_Nm_s_per_rad"])
    except (KeyError, TypeError, ValueError):
        raise BlockError(
            f"friction document: section {section!r} needs numbers coulomb_torque_Nm and viscous_Nm_s_per_rad"
        ) from None
    if not (math.isfinite(c) and math.isfinite(v)):
        raise BlockError(f"friction document: section {section!r}: expected finite values, got {c!r}, {v!r}")
    return max(c, 0.0), max(v, 0.0)  # as acquisition.plans.cpa.read_friction_section


def friction_feedforwards(documents: Any, fraction: float) -> tuple[Any, Any]:
    """(input, output) friction feed-forwards: ``documents.objects`` entries (even None) override
    the friction document's sections, which become Coulomb-viscous feed-forwards at ``fraction``
    (or at a section's own ``fraction`` and ``smoothing_velocity_rad_per_s`` when it has them)."""
    from dhcvt.acquisition.control.ratio_controller import CoulombViscousFeedForward

    objects = documents.objects
    out = []
    for name, section in (("input_friction", "input"), ("output_friction", "output")):
        if name in objects:
            out.append(objects[name])
            continue
        sec = friction_section(documents.friction, section)
        if sec is None:
            out.append(None)
            continue
        part = documents.friction[section]
        # optional keys of a feed-forward written by the host (a fit document has neither)
        smoothing = float(part.get("smoothing_velocity_rad_per_s", 0.5))
        share = float(part.get("fraction", fraction))
        out.append(CoulombViscousFeedForward(sec[0], sec[1], smoothing, share))
    return out[0], out[1]
