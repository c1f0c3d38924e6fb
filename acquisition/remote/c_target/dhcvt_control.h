/* The target-side control step of the C reference target: one call per period, one state struct.
 *
 *   dhcvt_control_configure(st, control_json, len, layout, layout_len, err, errlen)  load and
 *        validate the uploaded layout (the documents packed by the host,
 *        dhcvt.acquisition.target.layout); 0, or -1 with the validator's one-line reason;
 *   dhcvt_control_step(st, sp, counts, out)   the period's set-point and raw counters -> torques and
 *        the sample row; returns 0, or a fault code (FAULT_COMMAND: a set-point this control
 *        cannot follow; FAULT_INTERLOCK: an interlock tripped) with st->fault_text set;
 *   dhcvt_control_safe(st, reason)            enter the safe state (motor holds its angle with the
 *        document's safe torque bound, drive off); later steps keep it.
 *
 * control_target.c implements it with the one compiled dhcvt control step (servo, torque
 * abstraction, ratio controller with any compensator and the feed-forwards, interlocks). */
#ifndef DHCVT_CONTROL_H
#define DHCVT_CONTROL_H

#include <stddef.h>
#include <stdint.h>

#include "dhcvt_blocks.h"

typedef struct {
    /* configuration (control document) */
    double dt_s, planetary_constant, fixed_ratio, sphere_angle_at_motor_zero_rad, reduction;
    double sphere_angle_min_rad, sphere_angle_max_rad, motor_torque_limit_Nm, safe_torque_limit_Nm;
    double drive_torque_limit_Nm, counts_per_rad[3];
    int64_t counter_modulus[3];
    /* lead-lag PD C(s) = K_p(1 + s·τ_z)/(1 + s·τ_p) by Tustin (report eq. 2.5-2.8) */
    double kp_Nm_per_rad, tau_z_s, tau_p_s, b0, b1, a1;
    /* state */
    int started, safe, prev_mode;
    int64_t last_raw[3], unwrapped[3];
    double prev_error, prev_u, angle_start_rad, hold_angle_rad, prev_angle[3];
    char fault_text[256];
} dhcvt_control;

int dhcvt_control_configure(dhcvt_control *st, const char *control_json, size_t len, const uint8_t *layout,
                            size_t layout_len, char *err, size_t errlen);
int dhcvt_control_step(dhcvt_control *st, const dhcvt_setpoint *sp, const int64_t counts[3], dhcvt_sample *out);
void dhcvt_control_safe(dhcvt_control *st, const char *reason);

#endif
