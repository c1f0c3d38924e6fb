/* dhcvt target-side control: one period of the control layers of the DH-CVT rig.
 *
 * Portable C99, no dynamic allocation, one state struct. The equations are those of
 * dhcvt.acquisition.target.reference (servo PD eq. 2.5, torque abstraction eq. 4.2, ratio
 * controller after Bonilla 2016 with the hysteresis compensator hook, the optional ratio
 * feedback on the measured ratio (report 6.2 rec. 1) and the gravity and friction feed-forwards, the hand drill's push-only PI, the input motor's friction
 * feed-forward, the target-side interlocks), in the order of dhcvt.acquisition.target.reference.
 * Configured at run time: the constants and the compensator come from a packed layout
 * (dhcvt_layout.h; offsets in dhcvt_target_layout.h, generated from
 * dhcvt.acquisition.target.layout), so one compiled step runs every configuration.
 * The row structs have the byte layout of the numpy dtypes SETPOINT_DTYPE and SAMPLE_DTYPE.
 * Compile with -ffp-contract=off and without -ffast-math to match the Python step.
 */
#ifndef DHCVT_TARGET_H
#define DHCVT_TARGET_H

#include <stdint.h>
#include "dhcvt_target_layout.h"
#include "dhcvt_compensator.h"
#include "dhcvt_layout.h"

typedef struct {
    int64_t period;
    int32_t control_mode, drive_mode, flags, phase_index;
    double motor_angle_ref_rad, ratio_ref, ref_blend, load_angle_ref_rad, load_accel_ref_rad_per_s2,
        drive_torque_Nm, flywheel_speed_ref_rad_per_s;
} dhcvt_setpoint;

typedef struct {
    int64_t period, flywheel_counts, load_counts, motor_counts;
    int32_t control_mode, drive_mode, phase_index, status;
    double motor_torque_Nm, drive_torque_Nm, motor_angle_cmd_rad, ratio_desired, load_angle_ref_rad,
        servo_torque_Nm, flywheel_velocity_est_rad_per_s, load_velocity_est_rad_per_s,
        motor_velocity_est_rad_per_s, motor_angle_rad, load_angle_from_start_rad, ratio_measured;
    double truth[20]; /* NaN on hardware */
} dhcvt_sample;

typedef struct {
    int64_t ci[DHCVT_N_CI];
    double cf[DHCVT_N_CF];
    dhcvt_comp_state comp;
} dhcvt_target_state;

/* Before period 0 (the compensator is reset at the first period's motor angle). */
void dhcvt_target_init(dhcvt_target_state *s);

/* One period: raw counters at its start and its set-point -> the sample row (truth left as is).
 * Writes the motor torque and the drive torque to apply over the period into out. */
void dhcvt_target_step(dhcvt_target_state *s, const dhcvt_config *k, const dhcvt_setpoint *sp,
                       int64_t flywheel_counts, int64_t load_counts, int64_t motor_counts, dhcvt_sample *out);

/* Safe state now: drive off, motor holds its angle with the safe torque bound. */
void dhcvt_target_enter_safe_state(dhcvt_target_state *s, int64_t fault_code);

/* The step over recorded raw counters (n rows of 3 int64); truth left as given. Returns n. */
int64_t dhcvt_run_recorded(dhcvt_target_state *s, const dhcvt_config *k, const dhcvt_setpoint *sp,
                           const int64_t *counts, int64_t n, dhcvt_sample *out);

/* Software in the loop, one period: the step on the observation obs of the simulator (3 pre-modulo
 * counts, wrapped here as the hardware counts them, then the 20 truth values, copied into the row).
 * The simulator's loop (dhcvt.acquisition.sim.physics.run_sil_block) calls it once per period through
 * its address, then integrates the physics under the row's torques. Returns 1 when the interlock
 * tripped in this period (the target entered its safe state in it), else 0. */
int32_t dhcvt_sim_period(dhcvt_target_state *s, const dhcvt_config *k, const dhcvt_setpoint *sp,
                         const double *obs, dhcvt_sample *out);

int64_t dhcvt_sizeof_state(void);
int64_t dhcvt_sizeof_config(void);
int64_t dhcvt_sizeof_setpoint(void);
int64_t dhcvt_sizeof_sample(void);

#endif /* DHCVT_TARGET_H */
