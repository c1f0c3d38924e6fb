/* dhcvt target-side control, one period (see dhcvt_target.h). Written from the Python definition
 * dhcvt/acquisition/target/reference.py: the same operations in the same order. */
#include <math.h>
#include "dhcvt_target.h"

#define CI s->ci
#define CF s->cf
#define KI k->ki
#define KF k->kf


void dhcvt_target_init(dhcvt_target_state *s)
{
    int i;
    for (i = 0; i < DHCVT_N_CI; ++i) s->ci[i] = 0;
    for (i = 0; i < DHCVT_N_CF; ++i) s->cf[i] = 0.0;
    s->ci[DHCVT_CI_PREV_MODE] = -1;
}

void dhcvt_target_enter_safe_state(dhcvt_target_state *s, int64_t fault_code)
{
    if (s->ci[DHCVT_CI_SAFE] == 0) {
        s->ci[DHCVT_CI_SAFE] = 1;
        s->ci[DHCVT_CI_FAULT] = fault_code;
        s->cf[DHCVT_CF_HOLD] = s->cf[DHCVT_CF_MOTOR_ANGLE];
    }
}

static int64_t floor_mod(int64_t a, int64_t m)
{
    int64_t r;
    /* A counter modulus 2^bits: the same residue by a mask (unsigned, so modular by definition),
     * without the integer division. */
    if (m > 0 && (m & (m - 1)) == 0) return (int64_t)((uint64_t)a & (uint64_t)(m - 1));
    r = a % m;
    if (r != 0 && ((r < 0) != (m < 0))) r += m;
    return r;
}

/* EncoderTriple.update for channel j: unwrap, then the steady-state Kalman filter. */
static void encoder(dhcvt_target_state *s, const dhcvt_config *k, int j, int64_t raw,
                    double *angle_out, double *omega_out)
{
    int64_t mod = KI[2 * j], half = KI[2 * j + 1], count, offset;
    double rpc = KF[6 * j], dt = KF[6 * j + 1], h2 = KF[6 * j + 2];
    double k0 = KF[6 * j + 3], k1 = KF[6 * j + 4], k2 = KF[6 * j + 5];
    double angle, theta, omega, alpha, omega_pred, theta_pred, e;
    if (CI[DHCVT_CI_STARTED] == 0) {
        count = raw;
        offset = (count >= mod / 2) ? -mod : 0;
        angle = (double)(count + offset) * rpc;
        theta = angle; omega = 0.0; alpha = 0.0;
    } else {
        count = CI[3 * j + 1] + (floor_mod(raw - CI[3 * j] + half, mod) - half);
        offset = CI[3 * j + 2];
        angle = (double)(count + offset) * rpc;
        theta = CF[3 * j]; omega = CF[3 * j + 1]; alpha = CF[3 * j + 2];
    }
    omega_pred = omega + dt * alpha;
    theta_pred = theta + dt * omega + h2 * alpha;
    e = angle - theta_pred;
    CF[3 * j] = theta_pred + k0 * e;
    CF[3 * j + 1] = omega_pred + k1 * e;
    CF[3 * j + 2] = alpha + k2 * e;
    CI[3 * j] = raw;
    CI[3 * j + 1] = count;
    CI[3 * j + 2] = offset;
    *angle_out = angle;
    *omega_out = CF[3 * j + 1];
}

/* RatioController._track_values, gains at kf[o]. */
static double ratio_controller(dhcvt_target_state *s, const dhcvt_config *k, int o, double cmd,
                               double th_m, double phi, int *saturated)
{
    double dt = KF[o + DHCVT_RC_DT], kp = KF[o + DHCVT_RC_KP];
    double limit = KF[o + DHCVT_RC_LIMIT], neg_limit = KF[o + DHCVT_RC_NEG_LIMIT];
    double ff = 0.0, e, e_prev, v_prev, v_pd, integral, u;
    if (CI[DHCVT_CI_RC_CMD_SET] != 0) {
        double raw_velocity = (cmd - CF[DHCVT_CF_RC_CMD_PREV]) / dt;
        CF[DHCVT_CF_RC_CMD_VEL] += KF[o + DHCVT_RC_ALPHA] * (raw_velocity - CF[DHCVT_CF_RC_CMD_VEL]);
    }
    CF[DHCVT_CF_RC_CMD_PREV] = cmd;
    CI[DHCVT_CI_RC_CMD_SET] = 1;
    if (KF[o + DHCVT_RC_GRAVITY_ON] != 0.0 && KI[DHCVT_KI_HAS_GRAVITY] != 0)
        ff += -(-KF[DHCVT_KF_G_MGL] * cos(phi) + KF[DHCVT_KF_G_KL] * (KF[DHCVT_KF_G_PHI] - phi)) / KF[DHCVT_KF_G_N];
    if (KF[o + DHCVT_RC_FRICTION_ON] != 0.0) {
        double v = CF[DHCVT_CF_RC_CMD_VEL];
        ff += KF[o + DHCVT_RC_COULOMB] * tanh(v / KF[o + DHCVT_RC_VS]) + KF[o + DHCVT_RC_VISCOUS] * v;
    }
    e = cmd - th_m;
    if (CI[DHCVT_CI_RC_STARTED] != 0) {
        e_prev = CF[DHCVT_CF_RC_E];
        v_prev = CF[DHCVT_CF_RC_V];
    } else {
        e_prev = e;
        v_prev = kp * e;
        CI[DHCVT_CI_RC_STARTED] = 1;
    }
    v_pd = KF[o + DHCVT_RC_B0] * e + KF[o + DHCVT_RC_B1] * e_prev - KF[o + DHCVT_RC_A1] * v_prev;
    CF[DHCVT_CF_RC_E] = e;
    CF[DHCVT_CF_RC_V] = v_pd;
    integral = CF[DHCVT_CF_RC_INT];
    u = ff + v_pd + integral;
    *saturated = fabs(u) > limit;
    if (KF[o + DHCVT_RC_INTEGRATE] != 0.0 && !(*saturated && v_pd * u > 0)) {
        double i_lo = KF[o + DHCVT_RC_I_LO], i_hi = KF[o + DHCVT_RC_I_HI];
        integral = integral + v_pd * dt / KF[o + DHCVT_RC_TAU_I];
        integral = i_lo > integral ? i_lo : integral;
        CF[DHCVT_CF_RC_INT] = i_hi < integral ? i_hi : integral;
    }
    u = neg_limit > u ? neg_limit : u;
    u = limit < u ? limit : u;
    return u;
}

/* RatioFeedback.step: the correction of the desired sphere angle, rad (clamping anti-windup,
 * hold below the minimum flywheel speed or without FLAG_RATIO_FEEDBACK). */
static double ratio_feedback(dhcvt_target_state *s, const dhcvt_config *k, double phi, double w_f,
                             double w_l, int active, double X, double rfr2)
{
    double ref = CF[DHCVT_CF_FB_REF], integral, limit = KF[DHCVT_KF_FB_LIMIT], e, kp_e, candidate, u;
    ref = ref != ref ? phi : ref + KF[DHCVT_KF_FB_ALPHA] * (phi - ref);
    CF[DHCVT_CF_FB_REF] = ref;
    integral = CF[DHCVT_CF_FB_INT];
    if (!(active && isfinite(w_f) && isfinite(w_l) && fabs(w_f) >= KF[DHCVT_KF_FB_MINSPEED])) return integral;
    e = ref - atan(((w_l / w_f) * rfr2 + rfr2 * (1.0 + X)) / X);
    kp_e = KF[DHCVT_KF_FB_KP] * e;
    u = kp_e + integral;
    if (!(fabs(u) >= limit && e * u > 0)) {
        candidate = integral + KF[DHCVT_KF_FB_KI] * KF[DHCVT_KF_DT] * e;
        candidate = -limit > candidate ? -limit : candidate;
        integral = limit < candidate ? limit : candidate;
        CF[DHCVT_CF_FB_INT] = integral;
    }
    u = kp_e + integral;
    u = -limit > u ? -limit : u;
    return limit < u ? limit : u;
}

static double min2(double a, double b) { return b < a ? b : a; } /* Python min(a, b) */
static double max2(double a, double b) { return b > a ? b : a; } /* Python max(a, b) */

void dhcvt_target_step(dhcvt_target_state *s, const dhcvt_config *k, const dhcvt_setpoint *sp,
                       int64_t fc, int64_t lc, int64_t mc, dhcvt_sample *out)
{
    double th_f, w_f, th_l, w_l, th_m, w_m;
    double X = KF[DHCVT_KF_X], rfr2 = KF[DHCVT_KF_RFR2];
    double load_from_start, load_ref, servo_tau = 0.0, cmd, phi, ratio_desired, r = 0.0;
    double motor_tau, drive = 0.0, dl, measured;
    int32_t mode = sp->control_mode, drive_mode = sp->drive_mode, flags = sp->flags;
    int32_t status = 0;
    int safe = s->ci[DHCVT_CI_SAFE] != 0, entering, o, comp_on, clamped = 0, saturated = 0;

    encoder(s, k, 0, fc, &th_f, &w_f);
    encoder(s, k, 1, lc, &th_l, &w_l);
    encoder(s, k, 2, mc, &th_m, &w_m);
    CF[DHCVT_CF_MOTOR_ANGLE] = th_m;
    if (CI[DHCVT_CI_STARTED] == 0) {
        double phi0;
        CI[DHCVT_CI_STARTED] = 1;
        CF[DHCVT_CF_TH_F0] = th_f;
        CF[DHCVT_CF_TH_L0] = th_l;
        CF[DHCVT_CF_TH_M0] = th_m;
        phi0 = KF[DHCVT_KF_PHI0] + th_m / KF[DHCVT_KF_N];
        CF[DHCVT_CF_R_START] = (-rfr2 * (1.0 + X) + X * tan(phi0)) / rfr2;
        CF[DHCVT_CF_RC_E] = 0.0;
        CF[DHCVT_CF_RC_V] = 0.0;
        CF[DHCVT_CF_RC_INT] = 0.0;
        CI[DHCVT_CI_RC_CMD_SET] = 0;
        CF[DHCVT_CF_RC_CMD_VEL] = 0.0;
        CI[DHCVT_CI_RC_STARTED] = 0;
        CF[DHCVT_CF_FB_INT] = 0.0;
        CF[DHCVT_CF_FB_REF] = NAN;
        if (KI[DHCVT_KI_COMP_KIND] != 0) dhcvt_comp_reset(&k->comp, &s->comp, th_m); /* virgin at rest */
    }
    load_from_start = th_l - CF[DHCVT_CF_TH_L0];
    if (safe) {
        mode = 0; drive_mode = 0; flags = 0;
        status |= 1;
    }
    entering = mode != CI[DHCVT_CI_PREV_MODE];
    CI[DHCVT_CI_PREV_MODE] = mode;
    o = (flags & 2) != 0 ? DHCVT_KF_RCM : DHCVT_KF_RC;
    comp_on = (flags & 1) != 0 && KI[DHCVT_KI_COMP_KIND] != 0;
    load_ref = load_from_start;
    if (mode == 0) {
        if (entering && !safe) CF[DHCVT_CF_HOLD] = th_m;
        cmd = CF[DHCVT_CF_HOLD];
        phi = KF[DHCVT_KF_PHI0] + cmd / KF[DHCVT_KF_N];
        ratio_desired = (-rfr2 * (1.0 + X) + X * tan(phi)) / rfr2;
    } else if (mode == 1) {
        double b = sp->ref_blend, ref = sp->motor_angle_ref_rad;
        cmd = b == 1.0 ? ref : (1.0 - b) * CF[DHCVT_CF_TH_M0] + b * ref;
        phi = KF[DHCVT_KF_PHI0] + cmd / KF[DHCVT_KF_N];
        ratio_desired = (-rfr2 * (1.0 + X) + X * tan(phi)) / rfr2;
    } else {
        double lo, hi;
        if (mode == 2) {
            double b = sp->ref_blend, ref = sp->ratio_ref;
            r = b == 1.0 ? ref : (1.0 - b) * CF[DHCVT_CF_R_START] + b * ref;
        } else {
            double error, u_pd, tau, limit;
            if (entering) {
                double ra = 0.0;
                CF[DHCVT_CF_LOAD_ORIGIN] = load_from_start;
                CI[DHCVT_CI_SERVO_STARTED] = 0;
                CF[DHCVT_CF_SERVO_E] = 0.0;
                CF[DHCVT_CF_SERVO_U] = 0.0;
                ra = KF[DHCVT_KF_A_RMIN] > ra ? KF[DHCVT_KF_A_RMIN] : ra;
                CF[DHCVT_CF_ABS_RATIO] = KF[DHCVT_KF_A_RMAX] < ra ? KF[DHCVT_KF_A_RMAX] : ra;
                CF[DHCVT_CF_ABS_RATE] = 0.0;
                CF[DHCVT_CF_SERVO_INT] = 0.0;
            }
            load_ref = CF[DHCVT_CF_LOAD_ORIGIN] + sp->load_angle_ref_rad;
            error = load_ref - (th_l - CF[DHCVT_CF_TH_L0]);
            if (CI[DHCVT_CI_SERVO_STARTED] == 0) {
                CF[DHCVT_CF_SERVO_E] = error;
                CF[DHCVT_CF_SERVO_U] = KF[DHCVT_KF_S_KP] * error;
                CI[DHCVT_CI_SERVO_STARTED] = 1;
            }
            u_pd = KF[DHCVT_KF_S_B0] * error + KF[DHCVT_KF_S_B1] * CF[DHCVT_CF_SERVO_E] - KF[DHCVT_KF_S_A1] * CF[DHCVT_CF_SERVO_U];
            CF[DHCVT_CF_SERVO_E] = error;
            CF[DHCVT_CF_SERVO_U] = u_pd;
            tau = u_pd + CF[DHCVT_CF_SERVO_INT];
            if (KF[DHCVT_KF_S_ACC_ON] != 0.0) tau += KF[DHCVT_KF_S_INERTIA] * sp->load_accel_ref_rad_per_s2;
            limit = KF[DHCVT_KF_S_LIMIT];
            if (KF[DHCVT_KF_S_INT_ON] != 0.0 && !(fabs(tau) >= limit && error * tau > 0))
                CF[DHCVT_CF_SERVO_INT] += KF[DHCVT_KF_S_KP] * error * KF[DHCVT_KF_DT] / KF[DHCVT_KF_S_TI];
            tau = min2(max2(tau, -limit), limit);
            servo_tau = tau;
            if (!(isfinite(w_f) && isfinite(tau)) || fabs(w_f) < KF[DHCVT_KF_A_MINSPEED]) {
                CF[DHCVT_CF_ABS_RATE] = 0.0;
                r = CF[DHCVT_CF_ABS_RATIO];
            } else {
                double ratio = CF[DHCVT_CF_ABS_RATIO];
                double inertia_ratio = KF[DHCVT_KF_A_IF] / KF[DHCVT_KF_A_IL];
                double rate = tau * (ratio * ratio + inertia_ratio) / (KF[DHCVT_KF_A_IF] * w_f);
                double mr = KF[DHCVT_KF_A_MAXRATE];
                rate = min2(max2(rate, -mr), mr);
                r = ratio + rate * KF[DHCVT_KF_DT];
                r = min2(max2(r, KF[DHCVT_KF_A_RMIN]), KF[DHCVT_KF_A_RMAX]);
                CF[DHCVT_CF_ABS_RATE] = (r - ratio) / KF[DHCVT_KF_DT];
                CF[DHCVT_CF_ABS_RATIO] = r;
                status |= 8;
            }
        }
        lo = KF[o + DHCVT_RC_RMIN];
        hi = KF[o + DHCVT_RC_RMAX];
        r = lo > r ? lo : r;
        r = hi < r ? hi : r;
        phi = atan((r * rfr2 + rfr2 * (1.0 + X)) / X);
        if (KI[DHCVT_KI_HAS_FB] != 0)
            phi = phi + ratio_feedback(s, k, phi, w_f, w_l, (flags & 4) != 0 && CI[DHCVT_CI_COMP_CLAMPED] == 0, X, rfr2);
        if (comp_on) {
            cmd = dhcvt_comp_step(&k->comp, &s->comp, phi);
            clamped = s->comp.clamped != 0;
        } else {
            cmd = (phi - KF[DHCVT_KF_PHI0]) * KF[DHCVT_KF_N];
        }
        CI[DHCVT_CI_COMP_CLAMPED] = clamped ? 1 : 0;
        ratio_desired = r;
    }
    motor_tau = ratio_controller(s, k, o, cmd, th_m, phi, &saturated);
    if (safe) {
        double bound = KF[DHCVT_KF_SAFE_TORQUE];
        motor_tau = -bound > motor_tau ? -bound : motor_tau;
        motor_tau = bound < motor_tau ? bound : motor_tau;
    }
    if (saturated) status |= 2;
    if (clamped) status |= 4;
    if (drive_mode == 1) {
        drive = sp->drive_torque_Nm;
    } else if (drive_mode == 2) {
        double target = sp->flywheel_speed_ref_rad_per_s;
        if (target != 0.0) {
            double sign = target >= 0 ? 1.0 : -1.0, error = sign * (target - w_f);
            double gain = KF[DHCVT_KF_D_GAIN], dlim = KF[DHCVT_KF_D_LIMIT], integral = CF[DHCVT_CF_DRILL_INT], u;
            if (fabs(error) <= KF[DHCVT_KF_D_BAND] * fabs(target))
                integral = integral + gain * error * KF[DHCVT_KF_DT] / KF[DHCVT_KF_D_TI];
            integral = 0.0 > integral ? 0.0 : integral;
            integral = dlim < integral ? dlim : integral;
            CF[DHCVT_CF_DRILL_INT] = integral;
            u = gain * error + integral;
            u = 0.0 > u ? 0.0 : u;
            u = dlim < u ? dlim : u;
            drive = sign * u;
        }
    } else if (drive_mode == 3) {
        if (KI[DHCVT_KI_HAS_IN_FF] != 0)
            drive = KF[DHCVT_KF_IN_FRAC] * (KF[DHCVT_KF_IN_C] * tanh(w_f / KF[DHCVT_KF_IN_VS]) + KF[DHCVT_KF_IN_V] * w_f);
        if (KI[DHCVT_KI_HAS_OUT_FF] != 0 && fabs(w_f) >= KF[DHCVT_KF_FF_MINSPEED])
            drive += KF[DHCVT_KF_OUT_FRAC] * (KF[DHCVT_KF_OUT_C] * tanh(w_l / KF[DHCVT_KF_OUT_VS]) + KF[DHCVT_KF_OUT_V] * w_l)
                     * w_l / w_f;
    }
    dl = KF[DHCVT_KF_DRIVE_LIMIT];
    drive = -dl > drive ? -dl : drive;
    drive = dl < drive ? dl : drive;
    measured = fabs(w_f) < KF[DHCVT_KF_MEAS_MIN] ? 0.0 : w_l / w_f;
    if (!safe) {
        double phi_est = KF[DHCVT_KF_PHI0] + th_m / KF[DHCVT_KF_N];
        if (!(isfinite(motor_tau) && isfinite(drive) && isfinite(cmd))) {
            CI[DHCVT_CI_SAFE] = 1; CI[DHCVT_CI_FAULT] = 1; CF[DHCVT_CF_FAULT_VALUE] = motor_tau; CF[DHCVT_CF_HOLD] = th_m;
        } else if (!(KF[DHCVT_KF_SPH_MIN] <= phi_est && phi_est <= KF[DHCVT_KF_SPH_MAX])) {
            CI[DHCVT_CI_SAFE] = 1; CI[DHCVT_CI_FAULT] = 2; CF[DHCVT_CF_FAULT_VALUE] = phi_est; CF[DHCVT_CF_HOLD] = th_m;
        } else if (fabs(w_f) > KF[DHCVT_KF_MAX_SPEED]) {
            CI[DHCVT_CI_SAFE] = 1; CI[DHCVT_CI_FAULT] = 3; CF[DHCVT_CF_FAULT_VALUE] = w_f; CF[DHCVT_CF_HOLD] = th_m;
        }
    }
    CI[DHCVT_CI_PERIOD] += 1;
    out->period = sp->period;
    out->flywheel_counts = fc;
    out->load_counts = lc;
    out->motor_counts = mc;
    out->control_mode = mode;
    out->drive_mode = drive_mode;
    out->phase_index = sp->phase_index;
    out->status = status;
    out->motor_torque_Nm = motor_tau;
    out->drive_torque_Nm = drive;
    out->motor_angle_cmd_rad = cmd;
    out->ratio_desired = ratio_desired;
    out->load_angle_ref_rad = load_ref;
    out->servo_torque_Nm = servo_tau;
    out->flywheel_velocity_est_rad_per_s = w_f;
    out->load_velocity_est_rad_per_s = w_l;
    out->motor_velocity_est_rad_per_s = w_m;
    out->motor_angle_rad = th_m;
    out->load_angle_from_start_rad = load_from_start;
    out->ratio_measured = measured;
}

static int64_t floor_mod_counts(double count, int64_t m)
{
    return floor_mod((int64_t)count, m);
}

int64_t dhcvt_run_recorded(dhcvt_target_state *s, const dhcvt_config *k, const dhcvt_setpoint *sp,
                           const int64_t *counts, int64_t n, dhcvt_sample *out)
{
    int64_t i;
    for (i = 0; i < n; ++i)
        dhcvt_target_step(s, k, sp + i, counts[3 * i], counts[3 * i + 1], counts[3 * i + 2], out + i);
    return n;
}

int32_t dhcvt_sim_period(dhcvt_target_state *s, const dhcvt_config *k, const dhcvt_setpoint *sp,
                         const double *obs, dhcvt_sample *out)
{
    int64_t was_safe = s->ci[DHCVT_CI_SAFE];
    int64_t fc = floor_mod_counts(obs[0], KI[0]), lc = floor_mod_counts(obs[1], KI[2]);
    int64_t mc = floor_mod_counts(obs[2], KI[4]);
    int j;
    for (j = 0; j < 20; ++j) out->truth[j] = obs[3 + j];
    dhcvt_target_step(s, k, sp, fc, lc, mc, out);
    return was_safe == 0 && s->ci[DHCVT_CI_SAFE] != 0;
}

int64_t dhcvt_sizeof_state(void) { return (int64_t)sizeof(dhcvt_target_state); }
int64_t dhcvt_sizeof_config(void) { return (int64_t)sizeof(dhcvt_config); }
int64_t dhcvt_sizeof_setpoint(void) { return (int64_t)sizeof(dhcvt_setpoint); }
int64_t dhcvt_sizeof_sample(void) { return (int64_t)sizeof(dhcvt_sample); }
