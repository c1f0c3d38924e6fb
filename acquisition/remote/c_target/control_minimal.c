/* Minimal target-side control of the C reference target (see dhcvt_control.h).
 *
 * Motor-angle servo in the report's form C(s) = K_p(1 + s·τ_z)/(1 + s·τ_p) (eq. 2.5), discretised
 * by Tustin: u_k = b0·e_k + b1·e_{k−1} − a1·u_{k−1}, b0 = K_p(2τ_z + T)/(2τ_p + T),
 * b1 = K_p(T − 2τ_z)/(2τ_p + T), a1 = (T − 2τ_p)/(2τ_p + T); |u| ≤ the motor torque limit.
 * Set-points: MODE_HOLD (the angle at entry), MODE_MOTOR_ANGLE (θ = (1−b)·θ_start + b·ref), MODE_RATIO
 * (desired ratio → sphere angle by the inverse of eq. 5.1, tan φ = r_fr²(r + 1 + X)/X, → motor angle
 * by the nominal map θ = (φ − φ0)·N); drive DRIVE_OFF or DRIVE_TORQUE (clamped to the drive limit).
 * MODE_LOAD_ANGLE and the drill/friction drive modes need the full control layers: refused with a
 * FAULT_COMMAND naming the mode. Interlock: the nominal sphere angle of the measured motor angle
 * outside the document's end stops. */
#include "dhcvt_control.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dhcvt_wire.h"

static const double TWO_PI = 6.283185307179586;

/* The number after "key": at or after `from` in the document (a flat scan; the control document
 * holds numbers only and its keys are unique within their section). */
static int json_number(const char *doc, size_t len, const char *section, const char *key, double *out) {
    char pat[96];
    const char *p = doc, *end = doc + len, *hit;
    size_t plen;
    if (section != NULL) {
        snprintf(pat, sizeof pat, "\"%s\"", section);
        plen = strlen(pat);
        while (p + plen <= end && strncmp(p, pat, plen) != 0) ++p;
        if (p + plen > end) return -1;
    }
    snprintf(pat, sizeof pat, "\"%s\"", key);
    plen = strlen(pat);
    for (hit = p; hit + plen <= end; ++hit) {
        if (strncmp(hit, pat, plen) == 0) {
            char num[64];
            const char *q = hit + plen;
            size_t n = 0;
            char *stop;
            while (q < end && (*q == ' ' || *q == ':')) ++q;
            while (q < end && n + 1 < sizeof num && strchr("+-0123456789.eE", *q) != NULL) num[n++] = *q++;
            num[n] = '\0';
            if (n == 0) return -1;
            *out = strtod(num, &stop);
            return (*stop == '\0' && isfinite(*out)) ? 0 : -1;
        }
    }
    return -1;
}

int dhcvt_control_configure(dhcvt_control *st, const char *doc, size_t len, char *err, size_t errlen) {
    static const char *enc_names[3] = {"flywheel", "load", "motor"};
    struct { const char *section, *key; double *dst; } req[] = {
        {NULL, "period_s", &st->dt_s},
        {"ratio_map", "planetary_constant", &st->planetary_constant},
        {"ratio_map", "fixed_ratio", &st->fixed_ratio},
        {"motor_to_sphere", "sphere_angle_at_motor_zero_rad", &st->sphere_angle_at_motor_zero_rad},
        {"motor_to_sphere", "reduction", &st->reduction},
        {"interlocks", "sphere_angle_min_rad", &st->sphere_angle_min_rad},
        {"interlocks", "sphere_angle_max_rad", &st->sphere_angle_max_rad},
        {"interlocks", "motor_torque_limit_Nm", &st->motor_torque_limit_Nm},
        {"interlocks", "safe_motor_torque_limit_Nm", &st->safe_torque_limit_Nm},
        {NULL, "drive_torque_limit_Nm", &st->drive_torque_limit_Nm},
    };
    size_t i;
    double T;
    memset(st, 0, sizeof *st);
    if (doc == NULL) {
        snprintf(err, errlen, "no control document uploaded (kind 'control')");
        return -1;
    }
    for (i = 0; i < sizeof req / sizeof req[0]; ++i) {
        if (json_number(doc, len, req[i].section, req[i].key, req[i].dst) != 0) {
            snprintf(err, errlen, "control document: %s%s%s missing or not a finite number",
                     req[i].section ? req[i].section : "", req[i].section ? "." : "", req[i].key);
            return -1;
        }
    }
    for (i = 0; i < 3; ++i) {
        double cpr, bits;
        char sec[32];
        snprintf(sec, sizeof sec, "%s", enc_names[i]);
        if (json_number(doc, len, sec, "counts_per_rev", &cpr) != 0 ||
            json_number(doc, len, sec, "counter_bits", &bits) != 0 || cpr <= 0 || bits < 8 || bits > 62) {
            snprintf(err, errlen, "control document: encoders.%s needs counts_per_rev > 0 and counter_bits in 8..62",
                     enc_names[i]);
            return -1;
        }
        st->counts_per_rad[i] = cpr / TWO_PI;
        st->counter_modulus[i] = (int64_t)1 << (int)bits;
    }
    if (!(st->dt_s > 0.0 && st->dt_s < 1.0) || !(st->reduction > 0.0) ||
        !(st->sphere_angle_min_rad < st->sphere_angle_max_rad) || !(st->motor_torque_limit_Nm > 0.0)) {
        snprintf(err, errlen, "control document: period_s, reduction, end stops or torque limit out of range");
        return -1;
    }
    /* servo tuning of the reference control (motor shaft): crossover ≈ 280 rad/s on 3.9e-6 kg·m² */
    st->kp_Nm_per_rad = 0.3;
    st->tau_z_s = 0.005;
    st->tau_p_s = 0.0005;
    T = st->dt_s;
    st->b0 = st->kp_Nm_per_rad * (2.0 * st->tau_z_s + T) / (2.0 * st->tau_p_s + T);
    st->b1 = st->kp_Nm_per_rad * (T - 2.0 * st->tau_z_s) / (2.0 * st->tau_p_s + T);
    st->a1 = (T - 2.0 * st->tau_p_s) / (2.0 * st->tau_p_s + T);
    st->prev_mode = -1;
    return 0;
}

static double unwrap(dhcvt_control *st, int i, int64_t raw) {
    if (!st->started) {
        int64_t half = st->counter_modulus[i] / 2;
        st->unwrapped[i] = raw >= half ? raw - st->counter_modulus[i] : raw;
    } else {
        int64_t d = (raw - st->last_raw[i]) % st->counter_modulus[i];
        if (d < 0) d += st->counter_modulus[i];
        if (d >= st->counter_modulus[i] / 2) d -= st->counter_modulus[i];
        st->unwrapped[i] += d;
    }
    st->last_raw[i] = raw;
    return (double)st->unwrapped[i] / st->counts_per_rad[i];
}

void dhcvt_control_safe(dhcvt_control *st, const char *reason) {
    if (!st->safe) {
        st->safe = 1;
        st->hold_angle_rad = st->prev_angle[2];
        if (reason != NULL && st->fault_text[0] == '\0') snprintf(st->fault_text, sizeof st->fault_text, "%s", reason);
    }
}

int dhcvt_control_step(dhcvt_control *st, const dhcvt_setpoint *sp, const int64_t counts[3], dhcvt_sample *out) {
    double angle[3], vel[3], target, e, u, lim, phi, X = st->planetary_constant, rfr2 = st->fixed_ratio * st->fixed_ratio;
    double drive = 0.0;
    int i, code = 0;
    for (i = 0; i < 3; ++i) {
        angle[i] = unwrap(st, i, counts[i]);
        vel[i] = st->started ? (angle[i] - st->prev_angle[i]) / st->dt_s : 0.0;
    }
    if (!st->started) {
        st->angle_start_rad = angle[2];
        st->hold_angle_rad = angle[2];
        st->started = 1;
    }
    for (i = 0; i < 3; ++i) st->prev_angle[i] = angle[i];
    memset(out, 0, sizeof *out);
    out->period = sp->period;
    out->flywheel_counts = counts[0];
    out->load_counts = counts[1];
    out->motor_counts = counts[2];
    out->control_mode = sp->control_mode;
    out->drive_mode = sp->drive_mode;
    out->phase_index = sp->phase_index;
    out->ratio_desired = NAN;
    lim = st->motor_torque_limit_Nm;
    if (!st->safe) {
        double b = sp->ref_blend;
        if (sp->control_mode != st->prev_mode && sp->control_mode == MODE_HOLD) st->hold_angle_rad = angle[2];
        st->prev_mode = sp->control_mode;
        switch (sp->control_mode) {
        case MODE_HOLD:
            target = st->hold_angle_rad;
            break;
        case MODE_MOTOR_ANGLE:
            target = (1.0 - b) * st->angle_start_rad + b * sp->motor_angle_ref_rad;
            break;
        case MODE_RATIO: {
            double r_start, phi_start = st->sphere_angle_at_motor_zero_rad + st->angle_start_rad / st->reduction;
            double r;
            r_start = (-rfr2 * (1.0 + X) + X * tan(phi_start)) / rfr2;
            r = (1.0 - b) * r_start + b * sp->ratio_ref;
            out->ratio_desired = r;
            target = (atan(rfr2 * (r + 1.0 + X) / X) - st->sphere_angle_at_motor_zero_rad) * st->reduction;
            break;
        }
        default:
            snprintf(st->fault_text, sizeof st->fault_text,
                     "command: control_mode %d at period %lld needs the full target-side control layers; the C "
                     "reference control follows hold, motor-angle and ratio set-points", (int)sp->control_mode,
                     (long long)sp->period);
            dhcvt_control_safe(st, NULL);
            code = FAULT_COMMAND;
            target = st->hold_angle_rad;
        }
        if (code == 0) {
            if (sp->drive_mode == DRIVE_TORQUE) {
                drive = sp->drive_torque_Nm;
                if (drive > st->drive_torque_limit_Nm) drive = st->drive_torque_limit_Nm;
                if (drive < -st->drive_torque_limit_Nm) drive = -st->drive_torque_limit_Nm;
            } else if (sp->drive_mode != DRIVE_OFF) {
                snprintf(st->fault_text, sizeof st->fault_text,
                         "command: drive_mode %d at period %lld needs the full target-side control layers",
                         (int)sp->drive_mode, (long long)sp->period);
                dhcvt_control_safe(st, NULL);
                code = FAULT_COMMAND;
            }
            if (!isfinite(target) || !isfinite(drive)) {
                snprintf(st->fault_text, sizeof st->fault_text, "command: non-finite set-point at period %lld",
                         (long long)sp->period);
                dhcvt_control_safe(st, NULL);
                code = FAULT_COMMAND;
                drive = 0.0;
            }
        }
    } else {
        target = st->hold_angle_rad;
    }
    if (st->safe) {
        target = st->hold_angle_rad;
        lim = st->safe_torque_limit_Nm;
        drive = 0.0;
        out->status |= SAMPLE_STATUS_SAFE;
    }
    e = target - angle[2];
    u = st->b0 * e + st->b1 * st->prev_error - st->a1 * st->prev_u;
    if (u > lim) { u = lim; out->status |= SAMPLE_STATUS_SATURATED; }
    if (u < -lim) { u = -lim; out->status |= SAMPLE_STATUS_SATURATED; }
    st->prev_error = e;
    st->prev_u = u;
    phi = st->sphere_angle_at_motor_zero_rad + angle[2] / st->reduction;
    if (code == 0 && !st->safe && (phi < st->sphere_angle_min_rad || phi > st->sphere_angle_max_rad)) {
        snprintf(st->fault_text, sizeof st->fault_text,
                 "interlock end_stop: nominal sphere angle %.4f rad outside [%.4f, %.4f] rad at period %lld", phi,
                 st->sphere_angle_min_rad, st->sphere_angle_max_rad, (long long)sp->period);
        dhcvt_control_safe(st, NULL);
        code = FAULT_INTERLOCK;
    }
    out->motor_torque_Nm = u;
    out->drive_torque_Nm = drive;
    out->motor_angle_cmd_rad = target;
    out->servo_torque_Nm = 0.0;
    out->flywheel_velocity_est_rad_per_s = vel[0];
    out->load_velocity_est_rad_per_s = vel[1];
    out->motor_velocity_est_rad_per_s = vel[2];
    out->motor_angle_rad = angle[2];
    out->load_angle_from_start_rad = angle[1];
    out->ratio_measured = fabs(vel[0]) >= 2.0 ? vel[1] / vel[0] : 0.0;
    if (!isfinite(out->ratio_desired)) out->ratio_desired = 0.0;
    for (i = 0; i < N_TRUTH; ++i) out->truth[i] = NAN;
    return code;
}
