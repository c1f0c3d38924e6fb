/* Hardware abstraction of the C reference target: what a board port provides.
 *
 *   read_counters(ctx, counts)   raw encoder counters at the start of the period (flywheel, load,
 *                                motor), as the hardware counts them (wrapping modulo 2^bits);
 *   write_torques(ctx, m, d)     reconfiguration motor torque at the motor shaft and drive torque at
 *                                the flywheel, N·m, held over the period;
 *   tick(ctx)                    the end of the period: a board latches the torques at its timer
 *                                interrupt; the loopback stub integrates its model one period.
 *
 * The target's loop (dhcvt_target.c) calls them once per period, in this order, and paces the
 * periods on its own monotonic clock. */
#ifndef DHCVT_HAL_H
#define DHCVT_HAL_H

#include <stdint.h>

typedef struct {
    void *ctx;
    void (*read_counters)(void *ctx, int64_t counts[3]);
    void (*write_torques)(void *ctx, double motor_torque_Nm, double drive_torque_Nm);
    void (*tick)(void *ctx);
} dhcvt_hal;

/* The loopback hardware stub (hal_loopback.c): a rig. The reconfiguration motor drives the sphere
 * angle through a plain backlash between end stops; the flywheel drives the load through the
 * power-conserving CVT at the ratio of the sphere angle, with the load inertia reflected and
 * friction at both shafts (the equations are in hal_loopback.c); 32-bit counters. */
typedef struct {
    double dt_s, counts_per_rad;
    /* reconfiguration: motor side inertia, damping, reduction, backlash, end stops (sphere angle) */
    double motor_inertia_kg_m2, motor_damping_Nm_s_per_rad, reduction, sphere_angle_at_motor_zero_rad;
    double backlash_half_width_rad, sphere_angle_min_rad, sphere_angle_max_rad;
    /* ratio map (eq. 5.1) */
    double planetary_constant, fixed_ratio;
    /* drive train: flywheel, load side (fixed hemisphere + load), friction at both shafts */
    double flywheel_inertia_kg_m2, load_side_inertia_kg_m2;
    double input_coulomb_Nm, input_viscous_Nm_s_per_rad, output_coulomb_Nm, output_viscous_Nm_s_per_rad;
    double friction_smoothing_rad_per_s;
    /* state */
    double motor_angle_rad, motor_velocity_rad_per_s, sphere_angle_rad;
    double flywheel_angle_rad, flywheel_velocity_rad_per_s, load_angle_rad, load_velocity_rad_per_s;
    double motor_torque_Nm, drive_torque_Nm;
} dhcvt_loopback_rig;

void dhcvt_loopback_init(dhcvt_loopback_rig *rig, double dt_s);
dhcvt_hal dhcvt_loopback_hal(dhcvt_loopback_rig *rig);

#endif
