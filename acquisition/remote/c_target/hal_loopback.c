/* Loopback hardware stub of the C reference target (see dhcvt_hal.h).
 *
 * Motor (at the motor shaft): J_m·θ̈ = τ_m − b_m·θ̇; sphere angle φ = φ0 + θ/N (the nominal rigid
 * map, appendix A.2); ratio of eq. 5.1: r = (−r_fr²(1+X) + X·tan φ)/r_fr²; flywheel:
 * I_f·ω̇_f = τ_d − b_f·ω_f; load ω_l = r·ω_f. Semi-implicit Euler, 10 sub-steps per period.
 * Counters: floor(angle·counts_per_rad) modulo 2^32. */
#include <math.h>

#include "dhcvt_hal.h"

static const double TWO_PI = 6.283185307179586;

void dhcvt_loopback_init(dhcvt_loopback_rig *rig, double dt_s) {
    rig->dt_s = dt_s;
    rig->motor_inertia_kg_m2 = 3.9e-6;
    rig->motor_damping_Nm_s_per_rad = 2e-5;
    rig->flywheel_inertia_kg_m2 = 0.0155;
    rig->flywheel_damping_Nm_s_per_rad = 2e-4;
    rig->reduction = 201.57142857142856;
    rig->sphere_angle_at_motor_zero_rad = 0.8712735655310914;
    rig->planetary_constant = 3.55205047318612;
    rig->fixed_ratio = 0.9629771113870054;
    rig->counts_per_rad = 2000.0 / TWO_PI;
    rig->motor_angle_rad = rig->motor_velocity_rad_per_s = 0.0;
    rig->flywheel_angle_rad = rig->flywheel_velocity_rad_per_s = rig->load_angle_rad = 0.0;
    rig->motor_torque_Nm = rig->drive_torque_Nm = 0.0;
}

static int64_t counter32(double angle_rad, double counts_per_rad) {
    double c = floor(angle_rad * counts_per_rad);
    double m = fmod(c, 4294967296.0);
    if (m < 0) m += 4294967296.0;
    return (int64_t)m;
}

static void lb_read(void *ctx, int64_t counts[3]) {
    dhcvt_loopback_rig *r = (dhcvt_loopback_rig *)ctx;
    counts[0] = counter32(r->flywheel_angle_rad, r->counts_per_rad);
    counts[1] = counter32(r->load_angle_rad, r->counts_per_rad);
    counts[2] = counter32(r->motor_angle_rad, r->counts_per_rad);
}

static void lb_write(void *ctx, double motor_torque_Nm, double drive_torque_Nm) {
    dhcvt_loopback_rig *r = (dhcvt_loopback_rig *)ctx;
    r->motor_torque_Nm = motor_torque_Nm;
    r->drive_torque_Nm = drive_torque_Nm;
}

static void lb_tick(void *ctx) {
    dhcvt_loopback_rig *r = (dhcvt_loopback_rig *)ctx;
    const int n_sub = 10;
    double h = r->dt_s / n_sub, rfr2 = r->fixed_ratio * r->fixed_ratio;
    int i;
    for (i = 0; i < n_sub; ++i) {
        double phi, ratio;
        r->motor_velocity_rad_per_s +=
            h * (r->motor_torque_Nm - r->motor_damping_Nm_s_per_rad * r->motor_velocity_rad_per_s) /
            r->motor_inertia_kg_m2;
        r->motor_angle_rad += h * r->motor_velocity_rad_per_s;
        r->flywheel_velocity_rad_per_s +=
            h * (r->drive_torque_Nm - r->flywheel_damping_Nm_s_per_rad * r->flywheel_velocity_rad_per_s) /
            r->flywheel_inertia_kg_m2;
        r->flywheel_angle_rad += h * r->flywheel_velocity_rad_per_s;
        phi = r->sphere_angle_at_motor_zero_rad + r->motor_angle_rad / r->reduction;
        ratio = (-rfr2 * (1.0 + r->planetary_constant) + r->planetary_constant * tan(phi)) / rfr2;
        r->load_angle_rad += h * ratio * r->flywheel_velocity_rad_per_s;
    }
}

dhcvt_hal dhcvt_loopback_hal(dhcvt_loopback_rig *rig) {
    dhcvt_hal hal;
    hal.ctx = rig;
    hal.read_counters = lb_read;
    hal.write_torques = lb_write;
    hal.tick = lb_tick;
    return hal;
}
