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

/* The loopback hardware stub (hal_loopback.c): a rigid motor + belt + lever on the sphere frame
 * and a flywheel/load pair at the nominal ratio of the sphere angle; 32-bit counters. */
typedef struct {
    double dt_s, motor_inertia_kg_m2, motor_damping_Nm_s_per_rad;
    double flywheel_inertia_kg_m2, flywheel_damping_Nm_s_per_rad;
    double reduction, sphere_angle_at_motor_zero_rad, planetary_constant, fixed_ratio;
    double counts_per_rad;
    double motor_angle_rad, motor_velocity_rad_per_s, flywheel_angle_rad, flywheel_velocity_rad_per_s;
    double load_angle_rad, motor_torque_Nm, drive_torque_Nm;
} dhcvt_loopback_rig;

void dhcvt_loopback_init(dhcvt_loopback_rig *rig, double dt_s);
dhcvt_hal dhcvt_loopback_hal(dhcvt_loopback_rig *rig);

#endif
