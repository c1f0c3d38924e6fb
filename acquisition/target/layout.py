"""The packed layout: every document the control step runs, as one binary block.

The compiled control step (``c/dhcvt_target.c``) is configured at run time, not at export: the
host packs the documents once with :func:`pack_documents` and the in-process simulator
(:mod:`acquisition.target.cstep`) and the C target load the same bytes, validated first by the
C function ``dhcvt_layout_check`` (``c/dhcvt_layout.c``). The byte format is written down in
``c/dhcvt_layout.h``::

    header    "DHCVTLAY", uint32 schema, total bytes, n_ki, n_kf, family, inverse, n_channels,
              n_envelope                                                          (40 bytes)
    int64     ki[N_KI]          encoders' counter moduli, which layers are present
    double    kf[N_KF]          encoder filters, gains, limits, kinematics, interlocks
    compensator (family != 0):
    double    scalars[8]        offset, valid input range, tolerance, slope_ref, envelope range
    double    P[8][n]           the forward model's channels (hysteresis.play.pack_channels)
    double    Q[4][n]           the analytic inverses' play parameters
    double    E[10]             the generalized PI's envelopes

The offsets of ``ki``/``kf`` (and of the state arrays ``ci``/``cf``) are defined here, once; the
C header ``dhcvt_target_layout.h`` is generated from them (:func:`layout_header`).
"""

from __future__ import annotations

import hashlib
import struct
from typing import Any

import numpy as np

MAGIC = b"DHCVTLAY"
#: Schema version of the layout (``DHCVT_LAYOUT_SCHEMA`` in ``c/dhcvt_layout.h``).
SCHEMA_VERSION = 1
_HEADER = struct.Struct("<8s8I")

#: Model family names by code (``DHCVT_FAMILY_*``; the codes: hysteresis.codegen.FAMILY_*).
FAMILY_NAMES = ("none", "classical PI", "modified PI", "generalized PI", "KP Preisach")

# --- integer state ci ---------------------------------------------------------------------------
# encoders: (last raw, count, offset) for flywheel, load, motor at 0..8
(CI_STARTED, CI_PREV_MODE, CI_SAFE, CI_RC_STARTED, CI_RC_CMD_SET, CI_SERVO_STARTED, CI_FAULT, CI_PERIOD,
 CI_COMP_CLAMPED) = range(9, 18)
N_CI = 18
# --- float state cf -----------------------------------------------------------------------------
# encoders: (θ, ω, α) for flywheel, load, motor at 0..8
(CF_TH_F0, CF_TH_L0, CF_TH_M0, CF_R_START, CF_HOLD, CF_LOAD_ORIGIN, CF_SERVO_INT, CF_DRILL_INT, CF_ABS_RATIO,
 CF_ABS_RATE, CF_RC_E, CF_RC_V, CF_RC_INT, CF_RC_CMD_PREV, CF_RC_CMD_VEL, CF_SERVO_E, CF_SERVO_U, CF_FAULT_VALUE,
 CF_MOTOR_ANGLE, CF_FB_INT, CF_FB_REF) = range(9, 30)
N_CF = 30
# --- integer constants ki -----------------------------------------------------------------------
# encoders: (modulus, half) for flywheel, load, motor at 0..5
KI_COMP_KIND, KI_HAS_SERVO, KI_HAS_GRAVITY, KI_HAS_IN_FF, KI_HAS_OUT_FF, KI_HAS_FB = range(6, 12)
N_KI = 12
# --- float constants kf -------------------------------------------------------------------------
# encoders: (rad_per_count, dt, half_dt2, k0, k1, k2) per channel at 0..17
KF_RC = 18          # ratio controller, normal gains: RC_* offsets
N_RC = 19
(RC_DT, RC_ALPHA, RC_GRAVITY_ON, RC_FRICTION_ON, RC_KP, RC_LIMIT, RC_NEG_LIMIT, RC_INTEGRATE, RC_TAU_I, RC_I_LO,
 RC_I_HI, RC_B0, RC_B1, RC_A1, RC_COULOMB, RC_VISCOUS, RC_VS, RC_RMIN, RC_RMAX) = range(N_RC)
KF_RCM = KF_RC + N_RC  # motion gains
_KF_NAMED = (
    "X", "RFR2", "PHI0", "N", "G_MGL", "G_KL", "G_PHI", "G_N",
    "S_B0", "S_B1", "S_A1", "S_KP", "S_INT_ON", "S_TI", "S_ACC_ON", "S_INERTIA", "S_LIMIT",
    "A_IF", "A_IL", "A_RMIN", "A_RMAX", "A_MAXRATE", "A_MINSPEED", "DT",
    "D_GAIN", "D_TI", "D_LIMIT", "D_BAND", "DRIVE_LIMIT",
    "IN_C", "IN_V", "IN_VS", "IN_FRAC", "OUT_C", "OUT_V", "OUT_VS", "OUT_FRAC", "FF_MINSPEED",
    "SPH_MIN", "SPH_MAX", "MAX_SPEED", "SAFE_TORQUE", "MEAS_MIN",
    "FB_KI", "FB_KP", "FB_LIMIT", "FB_MINSPEED", "FB_ALPHA",
)
_B = KF_RCM + N_RC
(KF_X, KF_RFR2, KF_PHI0, KF_N, KF_G_MGL, KF_G_KL, KF_G_PHI, KF_G_N,
 KF_S_B0, KF_S_B1, KF_S_A1, KF_S_KP, KF_S_INT_ON, KF_S_TI, KF_S_ACC_ON, KF_S_INERTIA, KF_S_LIMIT,
 KF_A_IF, KF_A_IL, KF_A_RMIN, KF_A_RMAX, KF_A_MAXRATE, KF_A_MINSPEED, KF_DT,
 KF_D_GAIN, KF_D_TI, KF_D_LIMIT, KF_D_BAND, KF_DRIVE_LIMIT,
 KF_IN_C, KF_IN_V, KF_IN_VS, KF_IN_FRAC, KF_OUT_C, KF_OUT_V, KF_OUT_VS, KF_OUT_FRAC, KF_FF_MINSPEED,
 KF_SPH_MIN, KF_SPH_MAX, KF_MAX_SPEED, KF_SAFE_TORQUE, KF_MEAS_MIN,
 KF_FB_KI, KF_FB_KP, KF_FB_LIMIT, KF_FB_MINSPEED, KF_FB_ALPHA) = range(_B, _B + len(_KF_NAMED))
N_KF = _B + len(_KF_NAMED)
_RC_NAMES = ("DT", "ALPHA", "GRAVITY_ON", "FRICTION_ON", "KP", "LIMIT", "NEG_LIMIT", "INTEGRATE", "TAU_I", "I_LO",
             "I_HI", "B0", "B1", "A1", "COULOMB", "VISCOUS", "VS", "RMIN", "RMAX")


def kf_names() -> tuple[str, ...]:
    """The name of every float constant, in ``kf`` order (for the validator's reasons)."""
    names = [f"ENC_{ch}_{q}" for ch in ("FLYWHEEL", "LOAD", "MOTOR")
             for q in ("RAD_PER_COUNT", "DT", "HALF_DT2", "K0", "K1", "K2")]
    names += [f"RC_{n}" for n in _RC_NAMES] + [f"RCM_{n}" for n in _RC_NAMES]
    return tuple(names) + _KF_NAMED


def layout_header() -> str:
    """``dhcvt_target_layout.h``: every ``CI_/CF_/KI_/KF_/RC_`` offset and ``N_*`` size above."""
    lines = ["/* Generated by dhcvt from dhcvt/acquisition/target/layout.py: offsets of the flat arrays. */",
             "#ifndef DHCVT_TARGET_LAYOUT_H", "#define DHCVT_TARGET_LAYOUT_H"]
    g = globals()
    for name in sorted(g):
        value = g[name]
        if name.split("_")[0] in ("CI", "CF", "KI", "KF", "RC", "N") and isinstance(value, int):
            lines.append(f"#define DHCVT_{name} {value}")
    body = ", ".join(f'"{n}"' for n in kf_names())
    lines += [f"static const char *const dhcvt_kf_names[{N_KF}] = {{{body}}};", "#endif", ""]
    return "\n".join(lines)


def pack_constants(documents: Any) -> tuple[np.ndarray, np.ndarray]:
    """(ki, kf): the constant arrays of the documents (the offsets above).

    Each layer's constants are computed by the host-side class the reference step runs (the
    encoder filter gains, the ratio controller's and servo's Tustin coefficients), so the compiled
    step uses exactly the numbers the Python definition does.
    """
    from dhcvt.acquisition.control import EncoderChannel, RatioController
    from dhcvt.acquisition.control.encoders import EncoderTriple
    from dhcvt.acquisition.control.ratio_feedback import RatioFeedback
    from dhcvt.acquisition.control.servo import ServoPDParams, tustin_lead_lag
    from dhcvt.acquisition.rig import EncoderSpec
    from dhcvt.acquisition.target.documents import (
        friction_feedforwards,
        ratio_feedback_from_doc,
        ratio_params_from_doc,
    )
    from dhcvt.acquisition.target.reference import MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S
    from dhcvt.ident.kinematics import MotorToSphere, RatioMap

    c = documents.control
    dt = float(c["period_s"])
    ki = np.zeros(N_KI, dtype=np.int64)
    kf = np.zeros(N_KF)
    specs = {name: EncoderSpec(int(e["counts_per_rev"]), int(e["counter_bits"])) for name, e in c["encoders"].items()}
    triple = EncoderTriple(*(EncoderChannel(specs[n], dt) for n in ("flywheel", "load", "motor")))
    for j, (mod, half, rpc, edt, h2, k0, k1, k2) in enumerate(triple._consts):
        ki[2 * j], ki[2 * j + 1] = mod, half
        kf[6 * j: 6 * j + 6] = (rpc, edt, h2, k0, k1, k2)
    ratio_map = RatioMap(c["ratio_map"]["planetary_constant"], c["ratio_map"]["fixed_ratio"])
    m2s = MotorToSphere(c["motor_to_sphere"]["reduction"], c["motor_to_sphere"]["sphere_angle_at_motor_zero_rad"])
    for offset, key in ((KF_RC, "ratio_controller"), (KF_RCM, "ratio_controller_motion")):
        params = ratio_params_from_doc(c[key])
        ctl = RatioController(params, ratio_map, m2s, dt)
        kf[offset: offset + 14] = [float(v) for v in ctl._consts]
        kf[offset + RC_COULOMB] = params.coulomb_torque_Nm
        kf[offset + RC_VISCOUS] = params.viscous_Nm_s_per_rad
        kf[offset + RC_VS] = params.friction_smoothing_velocity_rad_per_s
        kf[offset + RC_RMIN] = params.ratio_min
        kf[offset + RC_RMAX] = params.ratio_max
    kf[KF_X] = ratio_map.planetary_constant
    kf[KF_RFR2] = ratio_map.fixed_ratio ** 2
    kf[KF_PHI0] = m2s.sphere_angle_at_motor_zero_rad
    kf[KF_N] = m2s.reduction
    g = c.get("gravity")
    if g is not None:
        ki[KI_HAS_GRAVITY] = 1
        kf[KF_G_MGL], kf[KF_G_KL] = g["m_g_L_Nm"], g["k_L2_Nm_per_rad"]
        kf[KF_G_PHI], kf[KF_G_N] = g["neutral_sphere_angle_rad"], g["reduction"]
    s = c.get("servo")
    if s is not None:
        ki[KI_HAS_SERVO] = 1
        sp = ServoPDParams(s["proportional_gain_Nm_per_rad"], s["zero_time_constant_s"], s["pole_time_constant_s"])
        kf[KF_S_B0], kf[KF_S_B1], kf[KF_S_A1] = tustin_lead_lag(sp, dt)
        kf[KF_S_KP] = sp.proportional_gain_Nm_per_rad
        kf[KF_S_INT_ON] = 0.0 if s["integral_time_s"] is None else 1.0
        kf[KF_S_TI] = 1.0 if s["integral_time_s"] is None else s["integral_time_s"]
        kf[KF_S_ACC_ON] = 1.0 if s["acceleration_feedforward"] else 0.0
        kf[KF_S_INERTIA] = s["inertia_kg_m2"]
        kf[KF_S_LIMIT] = s["torque_limit_Nm"]
    a = c["torque_abstraction"]
    kf[KF_A_IF], kf[KF_A_IL] = a["flywheel_inertia_kg_m2"], a["load_inertia_kg_m2"]
    kf[KF_A_RMIN], kf[KF_A_RMAX] = a["ratio_min"], a["ratio_max"]
    kf[KF_A_MAXRATE], kf[KF_A_MINSPEED] = a["max_ratio_rate_per_s"], a["min_flywheel_speed_rad_per_s"]
    kf[KF_DT] = dt
    d = c["drive"]
    kf[KF_D_GAIN], kf[KF_D_TI] = d["gain_Nm_s_per_rad"], d["integral_time_s"]
    kf[KF_D_LIMIT], kf[KF_D_BAND] = d["torque_limit_Nm"], d["integration_band_fraction"]
    kf[KF_DRIVE_LIMIT] = c["drive_torque_limit_Nm"]
    ff = c["friction_feedforward"]
    fraction = float(ff["input_fraction"])
    inp, out = friction_feedforwards(documents, fraction)
    if inp is not None:
        ki[KI_HAS_IN_FF] = 1
        kf[KF_IN_C], kf[KF_IN_V] = inp.coulomb_torque_Nm, inp.viscous_Nm_s_per_rad
        kf[KF_IN_VS], kf[KF_IN_FRAC] = inp.smoothing_velocity_rad_per_s, inp.fraction
    if out is not None:
        ki[KI_HAS_OUT_FF] = 1
        kf[KF_OUT_C], kf[KF_OUT_V] = out.coulomb_torque_Nm, out.viscous_Nm_s_per_rad
        kf[KF_OUT_VS], kf[KF_OUT_FRAC] = out.smoothing_velocity_rad_per_s, out.fraction
    kf[KF_FF_MINSPEED] = ff["min_flywheel_speed_rad_per_s"]
    il = c["interlocks"]
    kf[KF_SPH_MIN], kf[KF_SPH_MAX] = il["sphere_angle_min_rad"], il["sphere_angle_max_rad"]
    kf[KF_MAX_SPEED], kf[KF_SAFE_TORQUE] = il["max_flywheel_speed_rad_per_s"], il["safe_motor_torque_limit_Nm"]
    kf[KF_MEAS_MIN] = MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S
    fb = ratio_feedback_from_doc(c.get("ratio_feedback"))
    if fb is not None:
        ki[KI_HAS_FB] = 1
        kf[KF_FB_KI], kf[KF_FB_KP] = fb.integral_gain_per_s, fb.proportional_gain
        kf[KF_FB_LIMIT], kf[KF_FB_MINSPEED] = fb.correction_limit_rad, fb.min_flywheel_speed_rad_per_s
        kf[KF_FB_ALPHA] = RatioFeedback(fb, dt)._alpha
    return ki, kf


def compensator_block(compensator: Any) -> tuple[int, int, int, int, bytes]:
    """(family, inverse, n_channels, n_envelope, bytes) of a :class:`hysteresis.inverse.Compensator`:
    the configuration of the C compensator (:func:`hysteresis.codegen.compensator_arrays`), packed."""
    from dhcvt.hysteresis.codegen import compensator_arrays

    a = compensator_arrays(compensator.inverse)
    parts = [a["scalars"], a["P"].ravel()]
    if a["Q"] is not None:
        parts.append(a["Q"].ravel())
    n_env = 0
    if a["E"] is not None:
        parts.append(a["E"].ravel())
        n_env = a["E"].size
    block = np.concatenate(parts).astype("<f8").tobytes()
    return int(a["family"]), int(a["inverse"]), int(a["P"].shape[1]), n_env, block


def pack(ki: np.ndarray, kf: np.ndarray, compensator: Any) -> bytes:
    """The layout bytes of constant arrays and a compensator (or None)."""
    ki = np.ascontiguousarray(ki, dtype="<i8").copy()
    kf = np.ascontiguousarray(kf, dtype="<f8")
    if ki.size != N_KI or kf.size != N_KF:
        raise ValueError(f"layout: expected {N_KI} integer and {N_KF} float constants, got {ki.size} and {kf.size}")
    family = inverse = n = n_env = 0
    block = b""
    if compensator is not None:
        family, inverse, n, n_env, block = compensator_block(compensator)
    ki[KI_COMP_KIND] = inverse
    body = ki.tobytes() + kf.tobytes() + block
    total = _HEADER.size + len(body)
    return _HEADER.pack(MAGIC, SCHEMA_VERSION, total, N_KI, N_KF, family, inverse, n, n_env) + body


def pack_documents(documents: Any) -> bytes:
    """The layout of :class:`~acquisition.target.executor.TargetDocuments` (module docstring).

    Raises ``ValueError`` when a document holds a plugged-in object that has no layout form (a
    caller's own compensator or friction model): those run in the Python reference step only.
    """
    from dhcvt.acquisition.target.reference import compensator_from_documents
    comp = compensator_from_documents(documents)
    if not documents_only(documents, comp):
        raise ValueError("layout: the documents hold plugged-in objects (a compensator or friction model that is not "
                         "one of the documents' own kinds); they run in the Python reference step only")
    ki, kf = pack_constants(documents)
    return pack(ki, kf, comp)


def documents_only(documents: Any, compensator: Any) -> bool:
    """Whether the compensator and friction objects are the documents' own kinds (a
    :class:`hysteresis.inverse.Compensator`, Coulomb-viscous feed-forwards), i.e. have a layout form."""
    from dhcvt.acquisition.control.ratio_controller import CoulombViscousFeedForward
    from dhcvt.hysteresis.inverse import Compensator

    if compensator is not None and not isinstance(compensator, Compensator):
        return False
    for name in ("input_friction", "output_friction"):
        obj = documents.objects.get(name)
        if obj is not None and type(obj) is not CoulombViscousFeedForward:
            return False
    return True


def layout_hash(layout: bytes) -> str:
    """sha256 (hex) of a layout: the hash a target echoes for the configuration it runs."""
    return hashlib.sha256(bytes(layout)).hexdigest()


def header_fields(layout: bytes) -> dict[str, Any]:
    """The header of a layout as a dict (magic, schema, sizes, family, inverse)."""
    magic, schema, total, n_ki, n_kf, family, inverse, n, n_env = _HEADER.unpack_from(layout, 0)
    return {"magic": magic, "schema": schema, "total_bytes": total, "n_ki": n_ki, "n_kf": n_kf,
            "family": family, "inverse": inverse, "n_channels": n, "n_envelope": n_env}


__all__ = ["MAGIC", "SCHEMA_VERSION", "FAMILY_NAMES", "documents_only", "header_fields", "kf_names", "layout_hash", "layout_header",
           "pack", "pack_constants", "pack_documents"]
