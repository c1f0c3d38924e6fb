"""The target's control step compiled (numba): the equations of :mod:`acquisition.target.reference`.

:func:`control_step` is one period of the reference step written over flat arrays (state in
``ci``/``cf``, constants in ``ki``/``kf``, layouts below), operation for operation in the same
order, without fast-math: its outputs equal the reference's bit for bit except where numpy's
``arctan``/``tan`` of a 0-d array and libm's differ in the last bit (≤ 1e-12 relative, tested).
The compensator is the hysteresis package's own compiled step (``hysteresis.play``), called from
here. Two drivers:

* :func:`run_recorded_kernel` — the step over recorded counters (what a target would command);
* :func:`run_sim_kernel` — the simulator's physics (:func:`acquisition.sim.physics.advance_control_period`
  and :func:`~acquisition.sim.physics.observe`) and the step, a whole block of periods in one call.

Outputs are written straight into the sample block (:data:`acquisition.target.blocks.SAMPLE_DTYPE`,
a numba record array).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dhcvt.acquisition.sim import physics as ph
from dhcvt.hysteresis import play as _k

# --- integer state ci ---------------------------------------------------------------------------
# encoders: (last raw, count, offset) for flywheel, load, motor at 0..8
CI_STARTED, CI_PREV_MODE, CI_SAFE, CI_RC_STARTED, CI_RC_CMD_SET, CI_SERVO_STARTED, CI_FAULT, CI_PERIOD, CI_COMP_CLAMPED = range(9, 18)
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
_B = KF_RCM + N_RC
(KF_X, KF_RFR2, KF_PHI0, KF_N, KF_G_MGL, KF_G_KL, KF_G_PHI, KF_G_N,
 KF_S_B0, KF_S_B1, KF_S_A1, KF_S_KP, KF_S_INT_ON, KF_S_TI, KF_S_ACC_ON, KF_S_INERTIA, KF_S_LIMIT,
 KF_A_IF, KF_A_IL, KF_A_RMIN, KF_A_RMAX, KF_A_MAXRATE, KF_A_MINSPEED, KF_DT,
 KF_D_GAIN, KF_D_TI, KF_D_LIMIT, KF_D_BAND, KF_DRIVE_LIMIT,
 KF_IN_C, KF_IN_V, KF_IN_VS, KF_IN_FRAC, KF_OUT_C, KF_OUT_V, KF_OUT_VS, KF_OUT_FRAC, KF_FF_MINSPEED,
 KF_SPH_MIN, KF_SPH_MAX, KF_MAX_SPEED, KF_SAFE_TORQUE, KF_C_OFFSET, KF_C_LO, KF_C_HI, KF_C_TOL, KF_C_SLOPE,
 KF_MEAS_MIN, KF_FB_KI, KF_FB_KP, KF_FB_LIMIT, KF_FB_MINSPEED, KF_FB_ALPHA) = range(_B, _B + 53)
N_KF = _B + 53

# set-point columns passed as one float array sp_f (n, 7) and one int array sp_i (n, 5)
SPI_PERIOD, SPI_MODE, SPI_DRIVE_MODE, SPI_FLAGS, SPI_PHASE = range(5)
SPF_MOTOR_REF, SPF_RATIO_REF, SPF_BLEND, SPF_LOAD_REF, SPF_LOAD_ACC, SPF_DRIVE_TAU, SPF_SPEED_REF = range(7)

#: fault codes (CI_FAULT)
FAULT_NONE, FAULT_NON_FINITE, FAULT_END_STOP, FAULT_OVERSPEED, FAULT_EXTERNAL, FAULT_PHYSICS = range(6)

_STATUS_SAFE, _STATUS_SATURATED, _STATUS_COMP_CLAMPED, _STATUS_ACTUATING = 1, 2, 4, 8
#: Envelope array of a bracketing inverse built from plain plays (no generalized-PI envelope).
_NO_ENVELOPE = np.zeros(0)
_FLAG_RATIO_FEEDBACK = 4


@njit(cache=True)
def _ratio_feedback(cf, kf, phi, w_f, w_l, active, X, rfr2):
    """RatioFeedback.step (acquisition.control.ratio_feedback): the correction Δφ, rad."""
    ref = cf[CF_FB_REF]
    ref = phi if ref != ref else ref + kf[KF_FB_ALPHA] * (phi - ref)
    cf[CF_FB_REF] = ref
    integral = cf[CF_FB_INT]
    limit = kf[KF_FB_LIMIT]
    if not (active and math.isfinite(w_f) and math.isfinite(w_l) and abs(w_f) >= kf[KF_FB_MINSPEED]):
        return integral
    e = ref - np.arctan(((w_l / w_f) * rfr2 + rfr2 * (1.0 + X)) / X)
    kp_e = kf[KF_FB_KP] * e
    u = kp_e + integral
    if not (abs(u) >= limit and e * u > 0):
        candidate = integral + kf[KF_FB_KI] * kf[KF_DT] * e
        candidate = -limit if -limit > candidate else candidate
        integral = limit if limit < candidate else candidate
        cf[CF_FB_INT] = integral
    u = kp_e + integral
    u = -limit if -limit > u else u
    return limit if limit < u else u


@njit(cache=True)
def _encoder(ci, cf, ki, kf, j, raw):
    """One channel of EncoderTriple.update (j = 0 flywheel, 1 load, 2 motor): (angle, ω)."""
    mod = ki[2 * j]
    half = ki[2 * j + 1]
    rpc = kf[6 * j]
    dt = kf[6 * j + 1]
    h2 = kf[6 * j + 2]
    k0 = kf[6 * j + 3]
    k1 = kf[6 * j + 4]
    k2 = kf[6 * j + 5]
    if ci[CI_STARTED] == 0:
        count = raw
        offset = -mod if count >= mod // 2 else 0
        angle = (count + offset) * rpc
        theta, omega, alpha = angle, 0.0, 0.0
    else:
        count = ci[3 * j + 1] + (((raw - ci[3 * j] + half) % mod) - half)
        offset = ci[3 * j + 2]
        angle = (count + offset) * rpc
        theta, omega, alpha = cf[3 * j], cf[3 * j + 1], cf[3 * j + 2]
    omega_pred = omega + dt * alpha
    theta_pred = theta + dt * omega + h2 * alpha
    e = angle - theta_pred
    cf[3 * j] = theta_pred + k0 * e
    cf[3 * j + 1] = omega_pred + k1 * e
    cf[3 * j + 2] = alpha + k2 * e
    ci[3 * j] = raw
    ci[3 * j + 1] = count
    ci[3 * j + 2] = offset
    return angle, cf[3 * j + 1]


@njit(cache=True)
def _ratio_controller(ci, cf, ki, kf, o, cmd, th_m, phi):
    """RatioController._track_values (gains at kf[o:]): (u, saturated)."""
    dt = kf[o + RC_DT]
    kp = kf[o + RC_KP]
    limit = kf[o + RC_LIMIT]
    neg_limit = kf[o + RC_NEG_LIMIT]
    if ci[CI_RC_CMD_SET] != 0:
        raw_velocity = (cmd - cf[CF_RC_CMD_PREV]) / dt
        cf[CF_RC_CMD_VEL] += kf[o + RC_ALPHA] * (raw_velocity - cf[CF_RC_CMD_VEL])
    cf[CF_RC_CMD_PREV] = cmd
    ci[CI_RC_CMD_SET] = 1
    ff = 0.0
    if kf[o + RC_GRAVITY_ON] != 0.0 and ki[KI_HAS_GRAVITY] != 0:
        ff += -(-kf[KF_G_MGL] * math.cos(phi) + kf[KF_G_KL] * (kf[KF_G_PHI] - phi)) / kf[KF_G_N]
    if kf[o + RC_FRICTION_ON] != 0.0:
        v = cf[CF_RC_CMD_VEL]
        ff += kf[o + RC_COULOMB] * math.tanh(v / kf[o + RC_VS]) + kf[o + RC_VISCOUS] * v
    e = cmd - th_m
    if ci[CI_RC_STARTED] != 0:
        e_prev = cf[CF_RC_E]
        v_prev = cf[CF_RC_V]
    else:
        e_prev = e
        v_prev = kp * e
        ci[CI_RC_STARTED] = 1
    v_pd = kf[o + RC_B0] * e + kf[o + RC_B1] * e_prev - kf[o + RC_A1] * v_prev
    cf[CF_RC_E] = e
    cf[CF_RC_V] = v_pd
    integral = cf[CF_RC_INT]
    u = ff + v_pd + integral
    saturated = abs(u) > limit
    if kf[o + RC_INTEGRATE] != 0.0 and not (saturated and v_pd * u > 0):
        integral = integral + v_pd * dt / kf[o + RC_TAU_I]
        i_lo = kf[o + RC_I_LO]
        i_hi = kf[o + RC_I_HI]
        integral = i_lo if i_lo > integral else integral
        cf[CF_RC_INT] = i_hi if i_hi < integral else integral
    u = neg_limit if neg_limit > u else u
    u = limit if limit < u else u
    return u, saturated


@njit(cache=True)
def control_step(ci, cf, ki, kf, comp_P, comp_z, comp_flag, sp_i, sp_f, k, fc, lc, mc, out):
    """One period of the reference step (module docstring of acquisition.target.reference).

    Writes row ``k`` of the sample block ``out`` (without truth); returns (motor torque, drive torque).
    """
    th_f, w_f = _encoder(ci, cf, ki, kf, 0, fc)
    th_l, w_l = _encoder(ci, cf, ki, kf, 1, lc)
    th_m, w_m = _encoder(ci, cf, ki, kf, 2, mc)
    cf[CF_MOTOR_ANGLE] = th_m
    X = kf[KF_X]
    rfr2 = kf[KF_RFR2]
    if ci[CI_STARTED] == 0:
        ci[CI_STARTED] = 1
        cf[CF_TH_F0] = th_f
        cf[CF_TH_L0] = th_l
        cf[CF_TH_M0] = th_m
        phi0 = kf[KF_PHI0] + th_m / kf[KF_N]
        cf[CF_R_START] = (-rfr2 * (1.0 + X) + X * np.tan(phi0)) / rfr2
        # RatioController.reset (the compensator is reset by the caller)
        cf[CF_RC_E] = 0.0
        cf[CF_RC_V] = 0.0
        cf[CF_RC_INT] = 0.0
        ci[CI_RC_CMD_SET] = 0
        cf[CF_RC_CMD_VEL] = 0.0
        ci[CI_RC_STARTED] = 0
        cf[CF_FB_INT] = 0.0
        cf[CF_FB_REF] = np.nan
    load_from_start = th_l - cf[CF_TH_L0]
    mode = sp_i[k, SPI_MODE]
    drive_mode = sp_i[k, SPI_DRIVE_MODE]
    flags = sp_i[k, SPI_FLAGS]
    status = 0
    safe = ci[CI_SAFE] != 0
    if safe:
        mode = 0
        drive_mode = 0
        flags = 0
        status |= _STATUS_SAFE
    entering = mode != ci[CI_PREV_MODE]
    ci[CI_PREV_MODE] = mode
    o = KF_RCM if (flags & 2) != 0 else KF_RC
    comp_on = (flags & 1) != 0 and ki[KI_COMP_KIND] != 0
    load_ref = load_from_start
    servo_tau = 0.0
    clamped = False
    if mode == 0:  # hold
        if entering and not safe:
            cf[CF_HOLD] = th_m
        cmd = cf[CF_HOLD]
        phi = kf[KF_PHI0] + cmd / kf[KF_N]
        ratio_desired = (-rfr2 * (1.0 + X) + X * np.tan(phi)) / rfr2
    elif mode == 1:  # motor angle
        b = sp_f[k, SPF_BLEND]
        ref = sp_f[k, SPF_MOTOR_REF]
        cmd = ref if b == 1.0 else (1.0 - b) * cf[CF_TH_M0] + b * ref
        phi = kf[KF_PHI0] + cmd / kf[KF_N]
        ratio_desired = (-rfr2 * (1.0 + X) + X * np.tan(phi)) / rfr2
    else:
        if mode == 2:  # ratio
            b = sp_f[k, SPF_BLEND]
            ref = sp_f[k, SPF_RATIO_REF]
            r = ref if b == 1.0 else (1.0 - b) * cf[CF_R_START] + b * ref
        else:  # load angle: servo -> torque abstraction
            if entering:
                cf[CF_LOAD_ORIGIN] = load_from_start
                ci[CI_SERVO_STARTED] = 0
                cf[CF_SERVO_E] = 0.0
                cf[CF_SERVO_U] = 0.0
                ra = 0.0
                ra = kf[KF_A_RMIN] if kf[KF_A_RMIN] > ra else ra
                cf[CF_ABS_RATIO] = kf[KF_A_RMAX] if kf[KF_A_RMAX] < ra else ra
                cf[CF_ABS_RATE] = 0.0
                cf[CF_SERVO_INT] = 0.0
            load_ref = cf[CF_LOAD_ORIGIN] + sp_f[k, SPF_LOAD_REF]
            error = load_ref - (th_l - cf[CF_TH_L0])
            if ci[CI_SERVO_STARTED] == 0:
                cf[CF_SERVO_E] = error
                cf[CF_SERVO_U] = kf[KF_S_KP] * error
                ci[CI_SERVO_STARTED] = 1
            u_pd = kf[KF_S_B0] * error + kf[KF_S_B1] * cf[CF_SERVO_E] - kf[KF_S_A1] * cf[CF_SERVO_U]
            cf[CF_SERVO_E] = error
            cf[CF_SERVO_U] = u_pd
            tau = u_pd + cf[CF_SERVO_INT]
            if kf[KF_S_ACC_ON] != 0.0:
                tau += kf[KF_S_INERTIA] * sp_f[k, SPF_LOAD_ACC]
            limit = kf[KF_S_LIMIT]
            if kf[KF_S_INT_ON] != 0.0 and not (abs(tau) >= limit and error * tau > 0):
                cf[CF_SERVO_INT] += kf[KF_S_KP] * error * kf[KF_DT] / kf[KF_S_TI]
            tau = min(max(tau, -limit), limit)
            servo_tau = tau
            # TorqueAbstraction.step
            if not (math.isfinite(w_f) and math.isfinite(tau)) or abs(w_f) < kf[KF_A_MINSPEED]:
                cf[CF_ABS_RATE] = 0.0
                r = cf[CF_ABS_RATIO]
            else:
                ratio = cf[CF_ABS_RATIO]
                inertia_ratio = kf[KF_A_IF] / kf[KF_A_IL]
                rate = tau * (ratio * ratio + inertia_ratio) / (kf[KF_A_IF] * w_f)
                mr = kf[KF_A_MAXRATE]
                rate = min(max(rate, -mr), mr)
                r = ratio + rate * kf[KF_DT]
                r = min(max(r, kf[KF_A_RMIN]), kf[KF_A_RMAX])
                cf[CF_ABS_RATE] = (r - ratio) / kf[KF_DT]
                cf[CF_ABS_RATIO] = r
                status |= _STATUS_ACTUATING
        lo = kf[o + RC_RMIN]
        hi = kf[o + RC_RMAX]
        r = lo if lo > r else r
        r = hi if hi < r else r
        phi = np.arctan((r * rfr2 + rfr2 * (1.0 + X)) / X)
        if ki[KI_HAS_FB] != 0:
            active = (flags & _FLAG_RATIO_FEEDBACK) != 0 and ci[CI_COMP_CLAMPED] == 0
            phi = phi + _ratio_feedback(cf, kf, phi, w_f, w_l, active, X, rfr2)
        if comp_on:
            if ki[KI_COMP_KIND] == 1:
                cmd = _k._analytic_step(phi, comp_P, kf[KF_C_OFFSET], comp_z, kf[KF_C_LO], kf[KF_C_HI], comp_flag)
            else:
                cmd = _k._bracket_step(phi, comp_P, _NO_ENVELOPE, kf[KF_C_OFFSET], comp_z, kf[KF_C_LO], kf[KF_C_HI],
                                       kf[KF_C_TOL], kf[KF_C_SLOPE], comp_flag)
            clamped = comp_flag[0] != 0.0
        else:
            cmd = (phi - kf[KF_PHI0]) * kf[KF_N]
        ci[CI_COMP_CLAMPED] = 1 if clamped else 0
        ratio_desired = r
    motor_tau, saturated = _ratio_controller(ci, cf, ki, kf, o, cmd, th_m, phi)
    if safe:
        bound = kf[KF_SAFE_TORQUE]
        motor_tau = -bound if -bound > motor_tau else motor_tau
        motor_tau = bound if bound < motor_tau else motor_tau
    if saturated:
        status |= _STATUS_SATURATED
    if clamped:
        status |= _STATUS_COMP_CLAMPED
    drive = 0.0
    if drive_mode == 1:
        drive = sp_f[k, SPF_DRIVE_TAU]
    elif drive_mode == 2:
        target = sp_f[k, SPF_SPEED_REF]
        if target != 0.0:  # FlywheelDrive.torque_Nm
            sign = 1.0 if target >= 0 else -1.0
            error = sign * (target - w_f)
            gain = kf[KF_D_GAIN]
            dlim = kf[KF_D_LIMIT]
            integral = cf[CF_DRILL_INT]
            if abs(error) <= kf[KF_D_BAND] * abs(target):
                integral = integral + gain * error * kf[KF_DT] / kf[KF_D_TI]
            integral = 0.0 if 0.0 > integral else integral
            integral = dlim if dlim < integral else integral
            cf[CF_DRILL_INT] = integral
            u = gain * error + integral
            u = 0.0 if 0.0 > u else u
            u = dlim if dlim < u else u
            drive = sign * u
    elif drive_mode == 3:
        if ki[KI_HAS_IN_FF] != 0:
            drive = kf[KF_IN_FRAC] * (kf[KF_IN_C] * math.tanh(w_f / kf[KF_IN_VS]) + kf[KF_IN_V] * w_f)
        if ki[KI_HAS_OUT_FF] != 0 and abs(w_f) >= kf[KF_FF_MINSPEED]:
            drive += kf[KF_OUT_FRAC] * (kf[KF_OUT_C] * math.tanh(w_l / kf[KF_OUT_VS]) + kf[KF_OUT_V] * w_l) * w_l / w_f
    dl = kf[KF_DRIVE_LIMIT]
    drive = -dl if -dl > drive else drive
    drive = dl if dl < drive else drive
    measured = 0.0 if abs(w_f) < kf[KF_MEAS_MIN] else w_l / w_f
    if not safe:
        phi_est = kf[KF_PHI0] + th_m / kf[KF_N]
        if not (math.isfinite(motor_tau) and math.isfinite(drive) and math.isfinite(cmd)):
            ci[CI_SAFE] = 1
            ci[CI_FAULT] = FAULT_NON_FINITE
            cf[CF_FAULT_VALUE] = motor_tau
            cf[CF_HOLD] = th_m
        elif not (kf[KF_SPH_MIN] <= phi_est <= kf[KF_SPH_MAX]):
            ci[CI_SAFE] = 1
            ci[CI_FAULT] = FAULT_END_STOP
            cf[CF_FAULT_VALUE] = phi_est
            cf[CF_HOLD] = th_m
        elif abs(w_f) > kf[KF_MAX_SPEED]:
            ci[CI_SAFE] = 1
            ci[CI_FAULT] = FAULT_OVERSPEED
            cf[CF_FAULT_VALUE] = w_f
            cf[CF_HOLD] = th_m
    row = out[k]
    row.period = sp_i[k, SPI_PERIOD]
    row.flywheel_counts = fc
    row.load_counts = lc
    row.motor_counts = mc
    row.control_mode = mode
    row.drive_mode = drive_mode
    row.phase_index = sp_i[k, SPI_PHASE]
    row.status = status
    row.motor_torque_Nm = motor_tau
    row.drive_torque_Nm = drive
    row.motor_angle_cmd_rad = cmd
    row.ratio_desired = ratio_desired
    row.load_angle_ref_rad = load_ref
    row.servo_torque_Nm = servo_tau
    row.flywheel_velocity_est_rad_per_s = w_f
    row.load_velocity_est_rad_per_s = w_l
    row.motor_velocity_est_rad_per_s = w_m
    row.motor_angle_rad = th_m
    row.load_angle_from_start_rad = load_from_start
    row.ratio_measured = measured
    return motor_tau, drive


@njit(cache=True)
def _write_truth(row, obs):
    """The 20 truth channels (acquisition.target.blocks.TRUTH_FIELDS order) from ``obs[3:]``."""
    row.truth_sphere_angle_rad = obs[3]
    row.truth_sphere_velocity_rad_per_s = obs[4]
    row.truth_ratio = obs[5]
    row.truth_flywheel_angle_rad = obs[6]
    row.truth_flywheel_velocity_rad_per_s = obs[7]
    row.truth_load_angle_rad = obs[8]
    row.truth_load_velocity_rad_per_s = obs[9]
    row.truth_fixed_hemisphere_velocity_rad_per_s = obs[10]
    row.truth_motor_angle_rad = obs[11]
    row.truth_motor_velocity_rad_per_s = obs[12]
    row.truth_motor_torque_applied_Nm = obs[13]
    row.truth_drive_torque_applied_Nm = obs[14]
    row.truth_input_friction_torque_Nm = obs[15]
    row.truth_output_friction_torque_Nm = obs[16]
    row.truth_contact_friction_torque_Nm = obs[17]
    row.truth_transmission_torque_Nm = obs[18]
    row.truth_kinetic_energy_J = obs[19]
    row.truth_spring_energy_J = obs[20]
    row.truth_dissipated_energy_J = obs[21]
    row.truth_drive_work_J = obs[22]


@njit(cache=True)
def run_recorded_kernel(ci, cf, ki, kf, comp_P, comp_z, comp_flag, sp_i, sp_f, counts, out):
    """The step over recorded raw counters ``counts`` (n, 3); truth columns left as given."""
    n = sp_i.shape[0]
    for k in range(n):
        control_step(ci, cf, ki, kf, comp_P, comp_z, comp_flag, sp_i, sp_f, k,
                     counts[k, 0], counts[k, 1], counts[k, 2], out)
        ci[CI_PERIOD] += 1
    return n


@njit(cache=True)
def run_sim_kernel(ci, cf, ki, kf, comp_P, comp_z, comp_flag, sp_i, sp_f, out,
                   s, p, n_sub, h, q, noise, obs, stop_on_fault):
    """Physics + control for every row of the block; returns the number of periods run.

    ``obs`` holds the pending observation (3 pre-modulo counts, 20 truth values) of the current
    period's start; after each period the state is advanced and observed with ``noise[k]``.
    With ``stop_on_fault`` the block ends at the period in which a target interlock tripped.
    Returns -(k+1) if the physics became non-finite in period k.
    """
    n = sp_i.shape[0]
    for k in range(n):
        fc = np.int64(obs[0]) % ki[0]
        lc = np.int64(obs[1]) % ki[2]
        mc = np.int64(obs[2]) % ki[4]
        _write_truth(out[k], obs)
        was_safe = ci[CI_SAFE]
        motor_tau, drive = control_step(ci, cf, ki, kf, comp_P, comp_z, comp_flag, sp_i, sp_f, k, fc, lc, mc, out)
        ci[CI_PERIOD] += 1
        ok = ph.advance_control_period(s, p, motor_tau, drive, n_sub, h)
        counts, truth = ph.observe(s, q, noise, k)
        obs[0] = counts[0]
        obs[1] = counts[1]
        obs[2] = counts[2]
        for j in range(20):
            obs[3 + j] = truth[j]
        if not ok:
            return -(k + 1)
        if stop_on_fault and was_safe == 0 and ci[CI_SAFE] != 0:
            return k + 1
    return n
