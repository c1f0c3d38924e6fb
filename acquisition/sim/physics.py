"""Physics of the simulated DH-CVT: state layout, parameter packing and the compiled kernel.

One call of :func:`advance_control_period` integrates all physics sub-steps of one control
period (zero-order hold on the commands). The kernel is compiled with numba (``cache=True``);
state and parameters travel as flat float64 arrays whose layouts are the ``S_*`` and ``P_*``
indices below.

Drive train (report §3.1.5 fig. 3.6, §4.1)
------------------------------------------
Flywheel I_f —[transformer r]— port —(k1, c1)— fixed hemisphere J_h —(k2, c2)— load I_l.
The transformer is power conserving: port velocity r·ω_f, flywheel torque −r·τ_port. With
δ1 = x_port − θ_h, δ2 = θ_h − θ_l::

    I_f ω̇_f = −r·τ1 + τ_drive − τ_fi(ω_f)        τ1 = k1·δ1 + c1·(r·ω_f − ω_h)
    J_h ω̇_h = τ1 − τ2                              τ2 = k2·δ2 + c2·(ω_h − ω_l)
    I_l ω̇_l = τ2 − τ_fo(ω_l)
    δ̇1 = r·ω_f − ω_h,   δ̇2 = ω_h − ω_l

integrated with the implicit midpoint rule (a tridiagonal 3×3 solve per step), r held at its
mid-step value and friction linearised about the start of the step. The midpoint rule keeps the quadratic energy
E = ½I_fω_f² + ½J_hω_h² + ½I_lω_l² + ½k1δ1² + ½k2δ2² exactly, so the energy ledger
(E + dissipated − drive work) is constant to round-off; in the rigid limit (k → ∞) the
lossless dynamics reduce to eq. 4.1: ω_f² (I_f + (J_h + I_l) r²) = const.

Reconfiguration mechanism (report §2.2.3, §3.4, table A.2)
---------------------------------------------------------
Motor (J_m + J_gb) —[gearbox 1:35 with backlash, belt, flex arm: springs in series]— frame
(m·L²), with φ the sphere (lever) angle, N = 35·28.22/4.9 and Δ = φ0 + θ_m/N − φ::

    T = k_t·dz(Δ, b) + c_t·dz'(Δ, b)·(ω_m/N − ω_φ)

with dz the backlash dead zone of half-width b, softened to C¹ (soft flank contact):
dz = Δ − b·sign Δ for |Δ| ≥ 2b, dz = sign(Δ)·Δ²/(4b) inside.
    J_m ω̇_m = τ_m − T/N − τ_mf(ω_m)
    J_fr ω̇_φ = T − F_LuGre + τ_res(φ) + τ_stop(φ, ω_φ)
    τ_res(φ) = −m·g·L·cos φ + k_gc·L²·(φ_gc − φ)

LuGre (Canudas de Wit et al. 1995), level scaled with the contact normal force, which varies
along the stroke (flex-arm preload, a·sin φ) and with the lever load (the belt pull presses the
friction wheels together when it raises φ and relieves them when it lowers φ, β·T)::

    g(v) = (1 + a·sin φ)·max(0.2, 1 + β·T)·(F_c + (F_s − F_c)·exp(−(v/v_s)²))
    ż = v − σ0·|v|·z/g(v),    F = σ0·z + σ1·ż + σ2·v

z is advanced with implicit Euler for frozen v (stable for any step), the rest with
semi-implicit Euler.

Not modelled (documented simplifications): the reaction of the traction forces on the mobile
frame (the mechanism and the drive train couple only through r(φ)); CVT slip; the planet
inertia (report §3.1.6: negligible); gearbox and belt losses (100 % efficiency as in §3.2).
The hand drill is a torque source whose torque falls linearly to zero at its no-load speed;
the same command serves as the small input motor of recommendation 3. The hysteresis between motor angle and sphere angle emerges
from backlash, compliance and friction; there is no hysteresis operator here.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.extending import intrinsic

# Floating-point contraction (FMA) and reciprocal divisions, but NaN/Inf semantics kept so that
# the finiteness check after each control period stays valid.
_FAST = {"contract", "arcp", "nsz"}
# Every kernel uses numpy's error model: a float division by zero gives inf/nan (caught by that
# finiteness check) instead of a check and a Python exception on every division; no result of a
# non-zero division changes (the physics state is bit for bit the same), ~15 % less time.
# The per-sub-step helpers are inlined into the period loop (``inline="always"``, numba IR level:
# the same flags as the loop), so the compiler keeps the whole state and the loop-invariant
# parameter loads in registers instead of a call with a tuple return per helper and sub-step.

# --- state layout ---------------------------------------------------------------------------
S_FLYWHEEL_ANGLE = 0
S_FLYWHEEL_VEL = 1
S_HEMI_ANGLE = 2
S_HEMI_VEL = 3
S_LOAD_ANGLE = 4
S_LOAD_VEL = 5
S_DEFL1 = 6
S_DEFL2 = 7
S_MOTOR_ANGLE = 8
S_MOTOR_VEL = 9
S_SPHERE_ANGLE = 10
S_SPHERE_VEL = 11
S_LUGRE_Z = 12
S_E_DAMPER = 13
S_E_FRICTION_IN = 14
S_E_FRICTION_OUT = 15
S_W_DRIVE = 16
S_TAU_FRICTION_IN = 17
S_TAU_FRICTION_OUT = 18
S_TAU_LUGRE = 19
S_TAU_MOTOR = 20
S_TAU_DRIVE = 21
S_TAU_TRANSMISSION = 22
S_RATIO = 23
N_STATE = 24

# --- parameter layout -----------------------------------------------------------------------
(P_IF, P_JH, P_JL, P_K1, P_C1, P_K2, P_C2,
 P_FI_C, P_FI_B, P_FI_S, P_FI_VS, P_FI_EPS,
 P_FO_C, P_FO_B, P_FO_S, P_FO_VS, P_FO_EPS,
 P_X, P_RFR2,
 P_N, P_PHI0, P_JM, P_JFR, P_KT, P_CT, P_BL,
 P_MGL, P_KGC, P_PHIGC,
 P_S0, P_S1, P_S2, P_FC, P_FS, P_VS, P_AGAIN,
 P_MC, P_MB, P_MEPS, P_MLIM,
 P_KES, P_CES, P_PHIMIN, P_PHIMAX,
 P_DLIM, P_DNL, P_LGAIN,
 P_INV_N, P_INV_JM, P_INV_JFR,
 P_INV_MEPS, P_INV_VS, P_FI_INV_VS, P_FI_INV_EPS, P_FO_INV_VS, P_FO_INV_EPS, P_HALF_INV_BL) = range(57)
N_PARAM = 57


def pack_params(params) -> np.ndarray:
    """Flatten an :class:`acquisition.rig_params.RigParams` into the kernel's parameter array."""
    dt, fi, fo, rc = params.drive_train, params.input_friction, params.output_friction, params.reconfiguration
    p = np.zeros(N_PARAM)
    p[P_IF] = dt.flywheel_inertia_kg_m2
    p[P_JH] = dt.fixed_hemisphere_inertia_kg_m2
    p[P_JL] = dt.load_inertia_kg_m2
    p[P_K1] = dt.transformer_stiffness_Nm_per_rad
    p[P_C1] = dt.transformer_damping_Nm_s_per_rad
    p[P_K2] = dt.output_stiffness_Nm_per_rad
    p[P_C2] = dt.output_damping_Nm_s_per_rad
    for base, f in ((P_FI_C, fi), (P_FO_C, fo)):
        p[base + 0] = f.coulomb_torque_Nm
        p[base + 1] = f.viscous_Nm_s_per_rad
        p[base + 2] = f.stribeck_torque_Nm
        p[base + 3] = f.stribeck_velocity_rad_per_s
        p[base + 4] = f.smoothing_velocity_rad_per_s
    p[P_X] = params.ratio_map.planetary_constant
    p[P_RFR2] = params.ratio_map.fixed_ratio ** 2
    p[P_N] = rc.reduction()
    p[P_PHI0] = params.motor_to_sphere.sphere_angle_at_motor_zero_rad
    p[P_JM] = rc.motor_side_inertia_kg_m2()
    p[P_JFR] = rc.frame_inertia_kg_m2()
    p[P_KT] = rc.transmission_stiffness_Nm_per_rad()
    p[P_CT] = rc.transmission_damping_Nm_s_per_rad
    p[P_BL] = rc.backlash_at_lever_rad()
    p[P_MGL] = rc.frame_mass_kg * rc.gravity_m_per_s2 * rc.lever_length_m
    p[P_KGC] = rc.gravity_compensator_stiffness_N_per_m * rc.gravity_compensator_arm_m ** 2
    p[P_PHIGC] = rc.compensator_neutral_sphere_angle_rad()
    p[P_S0] = rc.lugre_stiffness_Nm_per_rad
    p[P_S1] = rc.lugre_damping_Nm_s_per_rad
    p[P_S2] = rc.lugre_viscous_Nm_s_per_rad
    p[P_FC] = rc.lugre_coulomb_torque_Nm
    p[P_FS] = rc.lugre_static_torque_Nm
    p[P_VS] = rc.lugre_stribeck_velocity_rad_per_s
    p[P_AGAIN] = rc.contact_force_angle_gain
    p[P_MC] = rc.motor_coulomb_torque_Nm
    p[P_MB] = rc.motor_viscous_Nm_s_per_rad
    p[P_MEPS] = rc.motor_smoothing_velocity_rad_per_s
    p[P_MLIM] = rc.motor_torque_limit_Nm
    p[P_KES] = rc.end_stop_stiffness_Nm_per_rad
    p[P_CES] = rc.end_stop_damping_Nm_s_per_rad
    p[P_PHIMIN] = params.sphere_angle_min_rad
    p[P_PHIMAX] = params.sphere_angle_max_rad
    p[P_DLIM] = params.drive_torque_limit_Nm
    p[P_DNL] = params.drive_no_load_speed_rad_per_s
    p[P_LGAIN] = rc.contact_force_load_gain_per_Nm
    p[P_INV_N] = 1.0 / p[P_N]
    p[P_INV_JM] = 1.0 / p[P_JM]
    p[P_INV_JFR] = 1.0 / p[P_JFR]
    # reciprocals of the velocity scales: the sub-steps multiply (the kernels' ``arcp`` allows it)
    p[P_INV_MEPS] = 1.0 / p[P_MEPS]
    p[P_INV_VS] = 1.0 / p[P_VS]
    p[P_FI_INV_VS] = 1.0 / p[P_FI_VS]
    p[P_FI_INV_EPS] = 1.0 / p[P_FI_EPS]
    p[P_FO_INV_VS] = 1.0 / p[P_FO_VS]
    p[P_FO_INV_EPS] = 1.0 / p[P_FO_EPS]
    p[P_HALF_INV_BL] = 0.5 / p[P_BL] if p[P_BL] > 0.0 else 0.0
    return p


@njit(cache=True, error_model="numpy")
def ratio_of_sphere_angle(p, phi):
    """Eq. 5.1: r = (−r_fr²(1 + X) + X·tan φ)/r_fr²."""
    return (-p[P_RFR2] * (1.0 + p[P_X]) + p[P_X] * math.tan(phi)) / p[P_RFR2]


@njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _tanh(x):
    """tanh, short-cut where it is ±1 to double precision (|x| > 19.1) or x − x³/3 (|x| < 1e-4)."""
    if x > 20.0:
        return 1.0
    if x < -20.0:
        return -1.0
    if abs(x) < 1e-4:
        return x - x * x * x / 3.0
    return math.tanh(x)


@njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _exp_neg(q):
    """exp(−q) for q ≥ 0: 0 beyond q = 60 (< 1e-26), 1 − q + q²/2 below q = 1e-5 (error < 2e-16)."""
    if q > 60.0:
        return 0.0
    if q < 1e-5:
        return 1.0 - q + 0.5 * q * q
    return math.exp(-q)


@njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def smooth_friction(v, fc, b, fs, inv_vs, inv_eps):
    """Friction torque opposing v and its derivative dτ/dv (see FrictionParams).

    τ = (F_c + F_s·exp(−(v/v_s)²))·tanh(v/ε) + b·v; the velocity scales come as reciprocals
    (1/v_s, 1/ε, packed once), so a sub-step multiplies instead of dividing.
    """
    u = v * inv_vs
    e = _exp_neg(u * u) if fs != 0.0 else 0.0
    level = fc + fs * e
    th = _tanh(v * inv_eps)
    tau = level * th + b * v
    dlevel = fs * e * (-2.0 * u * inv_vs)
    dtau = dlevel * th + level * (1.0 - th * th) * inv_eps + b
    return tau, dtau


@njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _flush(x):
    """Zero values below 1e-200 so that decays never reach subnormal floats (slow on x86)."""
    return 0.0 if abs(x) < 1e-200 else x


@njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _drive_train_step(p, r, drive_torque_Nm, h, wf0, wh0, wl0, d10, d20):
    """One implicit-midpoint step of the drive train at ratio r (pure: scalars in, scalars out).

    With mid-step velocities w̄ (w1 = 2w̄ − w0) and deflections δ̄ = δ0 + (h/2)·v̄ the midpoint
    rule M(w1 − w0) = h·f(w̄, δ̄) is a symmetric tridiagonal 3×3 system in w̄, solved directly.
    Friction is linearised about w0: τ ≈ τ(w0) + τ'(w0)·(w̄ − w0) (τ' clipped at 0).

    Returns the mid-step velocities (wf, wh, wl), the mid-step relative velocities of the two
    spring-dampers (v1, v2) and the friction torques (tau_fi, tau_fo) held over the step.
    """
    If = p[P_IF]
    Jh = p[P_JH]
    Jl = p[P_JL]
    k1 = p[P_K1]
    c1 = p[P_C1]
    k2 = p[P_K2]
    c2 = p[P_C2]
    fi0, dfi = smooth_friction(wf0, p[P_FI_C], p[P_FI_B], p[P_FI_S], p[P_FI_INV_VS], p[P_FI_INV_EPS])
    fo0, dfo = smooth_friction(wl0, p[P_FO_C], p[P_FO_B], p[P_FO_S], p[P_FO_INV_VS], p[P_FO_INV_EPS])
    if dfi < 0.0:
        dfi = 0.0
    if dfo < 0.0:
        dfo = 0.0
    hh = 0.5 * h
    kap1 = k1 * hh + c1
    kap2 = k2 * hh + c2
    F0 = drive_torque_Nm - (fi0 - dfi * wf0)
    F2 = -(fo0 - dfo * wl0)
    # tridiagonal system: diagonal d*, off-diagonals o01, o12, right-hand side b*
    d0 = If + hh * (kap1 * r * r + dfi)
    d1 = Jh + hh * (kap1 + kap2)
    d2 = Jl + hh * (kap2 + dfo)
    o01 = -hh * kap1 * r
    o12 = -hh * kap2
    b0 = If * wf0 + hh * (F0 - r * k1 * d10)
    b1 = Jh * wh0 + hh * (k1 * d10 - k2 * d20)
    b2 = Jl * wl0 + hh * (F2 + k2 * d20)
    # Thomas algorithm (three divisions)
    i0 = 1.0 / d0
    m1 = o01 * i0
    d1p = d1 - m1 * o01
    b1p = b1 - m1 * b0
    i1 = 1.0 / d1p
    m2 = o12 * i1
    d2p = d2 - m2 * o12
    b2p = b2 - m2 * b1p
    wl = b2p / d2p
    wh = (b1p - o12 * wl) * i1
    wf = (b0 - o01 * wh) * i0
    v1 = r * wf - wh
    v2 = wh - wl
    tau_fi = fi0 + dfi * (wf - wf0)
    tau_fo = fo0 + dfo * (wl - wl0)
    return wf, wh, wl, v1, v2, tau_fi, tau_fo


@njit(cache=True, error_model="numpy")
def gravity_residual_at_lever(p, phi):
    """τ_res(φ) = −m·g·L·cos φ + k_gc·L²·(φ_gc − φ), N·m."""
    return -p[P_MGL] * math.cos(phi) + p[P_KGC] * (p[P_PHIGC] - phi)


@njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _mechanism_step(p, motor_torque_Nm, h, sin_phi, cos_phi, thm, wm, phi, wphi, z):
    """One semi-implicit Euler step of the reconfiguration mechanism (pure: scalars in and out).

    ``sin_phi``/``cos_phi`` are taken once per control period by the caller: φ moves by less
    than 1e-3 rad in a period, so gravity and the contact-force factor change by < 0.1 %.
    Returns the new (thm, wm, phi, wphi, z), the LuGre torque F and the transmission torque T.
    """
    # transmission: backlash dead zone in series with belt + flex-arm spring, lever side
    invN = p[P_INV_N]
    d = p[P_PHI0] + thm * invN - phi
    b = p[P_BL]
    ad = abs(d)
    if ad >= 2.0 * b:
        dz = d - b if d > 0.0 else d + b
        slope = 1.0
    elif b > 0.0:
        # soft flank contact: C¹ quadratic dead zone, dz = sign(d)·d²/(4b) for |d| < 2b
        slope = ad * p[P_HALF_INV_BL]  # |d|/(2b)
        dz = 0.5 * d * slope
    else:
        dz = d
        slope = 1.0
    T = p[P_KT] * dz + p[P_CT] * slope * (wm * invN - wphi)
    # motor with smooth Coulomb + viscous friction
    tmf = p[P_MC] * _tanh(wm * p[P_INV_MEPS]) + p[P_MB] * wm
    wm_new = wm + h * (motor_torque_Nm - T * invN - tmf) * p[P_INV_JM]
    # LuGre friction at the contact/rail, level scaled by the contact normal force
    scale = (1.0 + p[P_AGAIN] * sin_phi) * max(0.2, 1.0 + p[P_LGAIN] * T)
    u = wphi * p[P_INV_VS]
    g = scale * (p[P_FC] + (p[P_FS] - p[P_FC]) * _exp_neg(u * u))
    av = abs(wphi)
    s0_av_over_g = p[P_S0] * av / g
    zdot = wphi - s0_av_over_g * z
    F = p[P_S0] * z + p[P_S1] * zdot + p[P_S2] * wphi
    # implicit Euler in z for frozen v: stable for any step, tends to z_ss = g·sign(v)/σ0
    z_new = (z + h * wphi) / (1.0 + h * s0_av_over_g)
    # gravity minus compensator, end stops
    tres = -p[P_MGL] * cos_phi + p[P_KGC] * (p[P_PHIGC] - phi)
    tstop = 0.0
    if phi < p[P_PHIMIN]:
        tstop = p[P_KES] * (p[P_PHIMIN] - phi) - p[P_CES] * wphi
    elif phi > p[P_PHIMAX]:
        tstop = p[P_KES] * (p[P_PHIMAX] - phi) - p[P_CES] * wphi
    wphi_new = wphi + h * (T - F + tres + tstop) * p[P_INV_JFR]
    wm_new = _flush(wm_new)
    wphi_new = _flush(wphi_new)
    return thm + h * wm_new, wm_new, phi + h * wphi_new, wphi_new, _flush(z_new), F, T


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def advance_control_period(s, p, motor_torque_cmd_Nm, drive_torque_cmd_Nm, n_sub, h):
    """Integrate ``n_sub`` physics steps of length ``h`` s under held commands (updates ``s``).

    The state lives in local variables over the sub-steps and is written back once, so the
    compiler keeps it in registers. Returns True when the state is finite afterwards.
    """
    lim = p[P_MLIM]
    tm = min(max(motor_torque_cmd_Nm, -lim), lim)
    dlim = p[P_DLIM]
    td_cmd = min(max(drive_torque_cmd_Nm, -dlim), dlim)
    inv_dnl = 1.0 / p[P_DNL]
    c1 = p[P_C1]
    c2 = p[P_C2]
    thf = s[S_FLYWHEEL_ANGLE]
    wf = s[S_FLYWHEEL_VEL]
    thh = s[S_HEMI_ANGLE]
    wh = s[S_HEMI_VEL]
    thl = s[S_LOAD_ANGLE]
    wl = s[S_LOAD_VEL]
    d1 = s[S_DEFL1]
    d2 = s[S_DEFL2]
    thm = s[S_MOTOR_ANGLE]
    wm = s[S_MOTOR_VEL]
    phi = s[S_SPHERE_ANGLE]
    wphi = s[S_SPHERE_VEL]
    z = s[S_LUGRE_Z]
    e_damp = s[S_E_DAMPER]
    e_fi = s[S_E_FRICTION_IN]
    e_fo = s[S_E_FRICTION_OUT]
    w_drive = s[S_W_DRIVE]
    sin_phi = math.sin(phi)
    cos_phi = math.cos(phi)
    # tan φ over the period by its Taylor series about φ0 (|φ − φ0| < 1e-3 rad in a period, so
    # the cubic remainder is < 1e-9 in tan φ): saves a tan per sub-step
    phi0 = phi
    t0 = sin_phi / cos_phi
    sec2 = 1.0 + t0 * t0
    X = p[P_X]
    rfr2 = p[P_RFR2]
    r_base = -(1.0 + X)
    x_over = X / rfr2
    F = s[S_TAU_LUGRE]
    T = s[S_TAU_TRANSMISSION]
    tau_fi = s[S_TAU_FRICTION_IN]
    tau_fo = s[S_TAU_FRICTION_OUT]
    td = s[S_TAU_DRIVE]
    r_mid = s[S_RATIO]
    for _ in range(n_sub):
        phi_old = phi
        thm, wm, phi, wphi, z, F, T = _mechanism_step(p, tm, h, sin_phi, cos_phi, thm, wm, phi, wphi, z)
        dphi = 0.5 * (phi_old + phi) - phi0
        r_mid = r_base + x_over * (t0 + sec2 * dphi * (1.0 + t0 * dphi))
        # Drive torque source (drill or input motor): a torque command within its torque-speed
        # envelope arrives as commanded (the Rig protocol's "torque at the flywheel shaft");
        # the envelope's available torque falls linearly from the limit to zero at the
        # no-load speed, and a larger command is cut to it.
        if td_cmd >= 0.0:
            fac = 1.0 - wf * inv_dnl
        else:
            fac = 1.0 + wf * inv_dnl
        fac = min(max(fac, 0.0), 1.0)
        avail = dlim * fac
        td = min(max(td_cmd, -avail), avail)
        wfm, whm, wlm, v1, v2, tau_fi, tau_fo = _drive_train_step(p, r_mid, td, h, wf, wh, wl, d1, d2)
        thf += h * wfm
        thh += h * whm
        thl += h * wlm
        wf = _flush(2.0 * wfm - wf)
        wh = _flush(2.0 * whm - wh)
        wl = _flush(2.0 * wlm - wl)
        d1 = _flush(d1 + h * v1)
        d2 = _flush(d2 + h * v2)
        e_damp += h * (c1 * v1 * v1 + c2 * v2 * v2)
        e_fi += h * tau_fi * wfm
        e_fo += h * tau_fo * wlm
        w_drive += h * td * wfm
    s[S_FLYWHEEL_ANGLE] = thf
    s[S_FLYWHEEL_VEL] = wf
    s[S_HEMI_ANGLE] = thh
    s[S_HEMI_VEL] = wh
    s[S_LOAD_ANGLE] = thl
    s[S_LOAD_VEL] = wl
    s[S_DEFL1] = d1
    s[S_DEFL2] = d2
    s[S_MOTOR_ANGLE] = thm
    s[S_MOTOR_VEL] = wm
    s[S_SPHERE_ANGLE] = phi
    s[S_SPHERE_VEL] = wphi
    s[S_LUGRE_Z] = z
    s[S_E_DAMPER] = e_damp
    s[S_E_FRICTION_IN] = e_fi
    s[S_E_FRICTION_OUT] = e_fo
    s[S_W_DRIVE] = w_drive
    s[S_TAU_FRICTION_IN] = tau_fi
    s[S_TAU_FRICTION_OUT] = tau_fo
    s[S_TAU_LUGRE] = F
    s[S_TAU_MOTOR] = tm
    s[S_TAU_DRIVE] = td
    s[S_TAU_TRANSMISSION] = T
    s[S_RATIO] = r_mid
    ok = True
    for i in range(N_STATE):
        if not math.isfinite(s[i]):
            ok = False
    return ok


#: Layout of the parameter array of :func:`observe`.
(Q_IF, Q_JH, Q_JL, Q_K1, Q_K2, Q_X, Q_RFR2, Q_CPR_FLYWHEEL, Q_CPR_LOAD, Q_CPR_MOTOR) = range(10)
N_OBSERVE_PARAM = 10


def pack_observe_params(p: np.ndarray, counts_per_rad: tuple[float, ...]) -> np.ndarray:
    """Parameter array of :func:`observe`: energies, ratio map, counts per rad."""
    q = np.zeros(N_OBSERVE_PARAM)
    q[Q_IF], q[Q_JH], q[Q_JL], q[Q_K1], q[Q_K2] = p[P_IF], p[P_JH], p[P_JL], p[P_K1], p[P_K2]
    q[Q_X], q[Q_RFR2] = p[P_X], p[P_RFR2]
    q[Q_CPR_FLYWHEEL], q[Q_CPR_LOAD], q[Q_CPR_MOTOR] = counts_per_rad
    return q


@njit(cache=True, error_model="numpy")
def observe(s, q, noise, i):
    """Truth channels and pre-modulo encoder counts of the state ``s``.

    No fast-math, and every value is computed by the same operations in the same order as
    the plain-Python formulas of ``SimRig`` (squares as products ``x * x``, correctly rounded in
    both; not ``x ** 2``, which is libm ``pow`` in Python, 15 ns a call), so the results are
    bit-identical to them.

    Parameters
    ----------
    s : ndarray
        Physics state (``S_*`` layout).
    q : ndarray
        :func:`pack_observe_params`.
    noise : ndarray, shape (n, 3)
        Read noise in counts of (flywheel, load, motor); row ``i`` is used.

    Returns
    -------
    counts : tuple of 3 floats
        ``floor(angle·counts_per_rad + noise)`` of the flywheel, load and motor encoders.
    truth : tuple of 20 floats
        In the order of ``acquisition.sim.simrig.TRUTH_KEYS``.
    """
    phi = s[S_SPHERE_ANGLE]
    wf = s[S_FLYWHEEL_VEL]
    wh = s[S_HEMI_VEL]
    wl = s[S_LOAD_VEL]
    d1 = s[S_DEFL1]
    d2 = s[S_DEFL2]
    X = q[Q_X]
    rfr2 = q[Q_RFR2]
    kin = 0.5 * (q[Q_IF] * (wf * wf) + q[Q_JH] * (wh * wh) + q[Q_JL] * (wl * wl))
    spring = 0.5 * (q[Q_K1] * (d1 * d1) + q[Q_K2] * (d2 * d2))
    thf = s[S_FLYWHEEL_ANGLE]
    thl = s[S_LOAD_ANGLE]
    thm = s[S_MOTOR_ANGLE]
    counts = (np.floor(thf * q[Q_CPR_FLYWHEEL] + noise[i, 0]), np.floor(thl * q[Q_CPR_LOAD] + noise[i, 1]),
              np.floor(thm * q[Q_CPR_MOTOR] + noise[i, 2]))
    truth = (
        phi, s[S_SPHERE_VEL], (-rfr2 * (1.0 + X) + X * math.tan(phi)) / rfr2,
        thf, wf, thl, wl, wh, thm, s[S_MOTOR_VEL],
        s[S_TAU_MOTOR], s[S_TAU_DRIVE], s[S_TAU_FRICTION_IN], s[S_TAU_FRICTION_OUT], s[S_TAU_LUGRE],
        s[S_TAU_TRANSMISSION], kin, spring, s[S_E_DAMPER] + s[S_E_FRICTION_IN] + s[S_E_FRICTION_OUT],
        s[S_W_DRIVE],
    )
    return counts, truth


@njit(cache=True, error_model="numpy")
def advance_and_observe(s, p, motor_torque_cmd_Nm, drive_torque_cmd_Nm, n_sub, h, q, noise, i):
    """:func:`advance_control_period` then :func:`observe`, one call: ``(ok, counts, truth)``."""
    ok = advance_control_period(s, p, motor_torque_cmd_Nm, drive_torque_cmd_Nm, n_sub, h)
    counts, truth = observe(s, q, noise, i)
    return ok, counts, truth


@njit(cache=True, error_model="numpy")
def run_open_loop(s, p, motor_torque_Nm, drive_torque_Nm, n_sub, h, record):
    """Advance len(motor_torque_Nm) control periods and record the state after each.

    For benchmarks and tests: ``record`` is (n_periods, N_STATE) and is filled in place.
    """
    for k in range(motor_torque_Nm.shape[0]):
        advance_control_period(s, p, motor_torque_Nm[k], drive_torque_Nm[k], n_sub, h)
        for i in range(N_STATE):
            record[k, i] = s[i]


@intrinsic
def _call_sim_period(typingctx, fn_address, state, config, setpoint, obs, row):  # pragma: no cover - compiled
    """Call the C step's ``int32_t dhcvt_sim_period(state*, config*, setpoint*, const double *obs,
    sample*)`` at the address ``fn_address`` (all arguments addresses, ``intp``)."""
    sig = types.int32(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        byte_ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [byte_ptr] * 5)
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(fn, [builder.inttoptr(a, byte_ptr) for a in args[1:]])

    return sig, codegen


@njit(cache=True, error_model="numpy")
def run_sil_block(period_fn, state_address, config_address, setpoints_address, setpoint_bytes, out, motor_column, drive_column,
                  s, p, n_sub, h, q, noise, obs, stop_on_fault):
    """Software in the loop over one set-point block: the compiled C control step and this physics.

    Per row ``i``: the C step (``dhcvt_sim_period`` of ``acquisition/target/c``, called through its
    address ``period_fn``) runs on the observation ``obs`` and writes sample row ``i``; then
    :func:`advance_control_period` integrates the period under the torques of that row and
    :func:`observe` (read-noise row ``i``) writes the next observation into ``obs``. No Python runs
    per period and the control is the C artefact itself (nothing of it is compiled here).

    Parameters
    ----------
    period_fn, state_address, config_address : int
        Addresses of ``dhcvt_sim_period``, the C step's state and its configuration.
    setpoints_address, setpoint_bytes : int
        Address of the set-point block (C-contiguous rows of the C set-point struct) and its row size.
    out : ndarray, shape (n, row_floats)
        The sample block viewed as float64 rows (C-contiguous; ``row_floats`` = row bytes / 8);
        ``motor_column`` and ``drive_column`` are the float indices of the two torques in a row.
    s, p, n_sub, h
        As for :func:`advance_control_period` (``s`` is advanced in place).
    q, noise
        As for :func:`observe`.
    obs : ndarray, shape (23,)
        The observation at the block's first period (3 pre-modulo counts, 20 truth values);
        holds the one after the block's last period run on return.
    stop_on_fault : bool
        End at the row whose interlock tripped.

    Returns
    -------
    int
        Rows run; ``-(i + 1)`` when the physics state became non-finite in row ``i``.
    """
    n = out.shape[0]
    out_bytes = out.shape[1] * 8
    out0 = out.ctypes.data
    obs_address = obs.ctypes.data
    for i in range(n):
        tripped = _call_sim_period(period_fn, state_address, config_address, setpoints_address + i * setpoint_bytes, obs_address,
                                   out0 + i * out_bytes)
        ok = advance_control_period(s, p, out[i, motor_column], out[i, drive_column], n_sub, h)
        counts, truth = observe(s, q, noise, i)
        obs[0] = counts[0]
        obs[1] = counts[1]
        obs[2] = counts[2]
        for j in range(20):
            obs[3 + j] = truth[j]
        if not ok:
            return -(i + 1)
        if stop_on_fault and tripped != 0:
            return i + 1
    return n


def drive_train_energy_J(s: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """(kinetic, spring) energy of the drive train in J for a state ``s``."""
    kin = 0.5 * (p[P_IF] * s[S_FLYWHEEL_VEL] ** 2 + p[P_JH] * s[S_HEMI_VEL] ** 2 + p[P_JL] * s[S_LOAD_VEL] ** 2)
    spring = 0.5 * (p[P_K1] * s[S_DEFL1] ** 2 + p[P_K2] * s[S_DEFL2] ** 2)
    return float(kin), float(spring)
