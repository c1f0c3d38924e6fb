/* Loopback hardware stub of the C reference target (see dhcvt_hal.h): a rig, so that plans, CPA
 * included, run end to end without hardware (tested: CPA, spin-down, ratio and motor-angle steps). The parameters are the as-built rig's
 * (acquisition/rigs/as-built.toml); 10 sub-steps per control period.
 *
 * Reconfiguration (report 2.2.3, 3.4; table A.2), motor side:
 *     J_m θ̈_m = τ_m − b_m θ̇_m,           J_m = J_motor + J_gearbox + (J_lever pulley + m L²)/N² (reflected),
 *                                         b_m = b_motor + (σ2 + c_t)/N² (the lever's viscous friction and
 *                                         the transmission damping, reflected)
 *     x = φ0 + θ_m/N                        the gearbox/belt output as a sphere angle (N = 35·28.22/4.9)
 *     φ = play(x; b):  φ = x − b if x − φ > b,  φ = x + b if x − φ < −b,  else φ holds
 * a plain backlash of half-width b = (gearbox backlash)/(28.22/4.9) at the lever; the sphere angle
 * stays within the end stops [φ_min, φ_max] (15°, 65°): a motor that pushes the lever into a stop
 * is stopped there (inelastic stop: θ_m clamped, θ̇_m = 0).
 *
 * Ratio (report eq. 5.1): r(φ) = (−r_fr²(1 + X) + X·tan φ)/r_fr².
 *
 * Drive train (report 3.1, 4.1), the stiff coupling in its reduced-inertia form: the CVT is power
 * conserving, ω_l = r·ω_f and τ_in = −r·τ_t at the flywheel for the traction torque τ_t at the load
 * side, whose inertia J_l = J_h + I_l (fixed hemisphere and load). With
 *     J_l ω̇_l = τ_t − τ_fo(ω_l),   I_f ω̇_f = τ_d − τ_fi(ω_f) − r·τ_t,   ω̇_l = ṙ ω_f + r ω̇_f
 * the flywheel equation is
 *     (I_f + J_l r²) ω̇_f = τ_d − τ_fi(ω_f) − r·τ_fo(r ω_f) − J_l r ṙ ω_f,
 * which without friction and drive keeps ω_f² (I_f + J_l r²) constant (report eq. 4.1). Friction
 * at both shafts is Coulomb + viscous, τ(ω) = F_c tanh(ω/ε) + b ω (input at the flywheel, report
 * 4.8/5.3.1; output at the load, 4.7.3), integrated linearly implicit (stable for any step).
 *
 * Not modelled (the simulator has them: acquisition/sim/physics.py): the belt/flex-arm compliance
 * and the lever's LuGre friction (so the stub's hysteresis is the backlash alone), the gravity
 * residual, the transformer and output spring-dampers, Stribeck friction, the drill's envelope.
 * Counters: floor(angle·counts_per_rad) modulo 2^32. */
#include <math.h>

#include "dhcvt_hal.h"

static const double TWO_PI = 6.283185307179586;

void dhcvt_loopback_init(dhcvt_loopback_rig *rig, double dt_s) {
    const double belt_ratio = 0.02822 / 0.0049;
    rig->dt_s = dt_s;
    rig->counts_per_rad = 2000.0 / TWO_PI;
    rig->reduction = 35.0 * belt_ratio;
    rig->motor_inertia_kg_m2 = 2.12e-6 + 1.7692e-7 +
                               (3.45035e-6 + 4.5 * 0.12 * 0.12) / (rig->reduction * rig->reduction);
    /* motor viscous friction + the lever's viscous LuGre term (sigma2) and the transmission damping, reflected */
    rig->motor_damping_Nm_s_per_rad = 1e-5 + (5.0 + 3.0) / (rig->reduction * rig->reduction);
    rig->sphere_angle_at_motor_zero_rad = 0.8712735655310914;
    rig->backlash_half_width_rad = 0.03 / belt_ratio;
    rig->sphere_angle_min_rad = 0.2617993877991494;
    rig->sphere_angle_max_rad = 1.1344640137963142;
    rig->planetary_constant = 3.55205047318612;
    rig->fixed_ratio = 0.9629771113870054;
    rig->flywheel_inertia_kg_m2 = 0.0155;
    rig->load_side_inertia_kg_m2 = 0.00063 + 0.00014074468085106383;
    rig->input_coulomb_Nm = 0.3;
    rig->input_viscous_Nm_s_per_rad = 0.004;
    rig->output_coulomb_Nm = 0.27;
    rig->output_viscous_Nm_s_per_rad = 0.002;
    rig->friction_smoothing_rad_per_s = 0.01;
    rig->motor_angle_rad = rig->motor_velocity_rad_per_s = 0.0;
    rig->sphere_angle_rad = rig->sphere_angle_at_motor_zero_rad;
    rig->flywheel_angle_rad = rig->flywheel_velocity_rad_per_s = 0.0;
    rig->load_angle_rad = rig->load_velocity_rad_per_s = 0.0;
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

static double ratio_of(const dhcvt_loopback_rig *r, double phi) {
    double rfr2 = r->fixed_ratio * r->fixed_ratio;
    return (-rfr2 * (1.0 + r->planetary_constant) + r->planetary_constant * tan(phi)) / rfr2;
}

/* Coulomb + viscous friction torque at velocity w and its slope (>= 0). */
static double friction(double w, double coulomb, double viscous, double eps, double *slope) {
    double t = tanh(w / eps);
    *slope = coulomb * (1.0 - t * t) / eps + viscous;
    return coulomb * t + viscous * w;
}

/* The motor and the play operator between end stops; the sphere angle after the sub-step. */
static void mechanism_step(dhcvt_loopback_rig *r, double h) {
    double x, lo = r->sphere_angle_min_rad, hi = r->sphere_angle_max_rad, b = r->backlash_half_width_rad;
    r->motor_velocity_rad_per_s += h * (r->motor_torque_Nm - r->motor_damping_Nm_s_per_rad * r->motor_velocity_rad_per_s) /
                                   r->motor_inertia_kg_m2;
    r->motor_angle_rad += h * r->motor_velocity_rad_per_s;
    x = r->sphere_angle_at_motor_zero_rad + r->motor_angle_rad / r->reduction;
    if (x - r->sphere_angle_rad > b) r->sphere_angle_rad = x - b;
    else if (x - r->sphere_angle_rad < -b) r->sphere_angle_rad = x + b;
    if (r->sphere_angle_rad > hi || r->sphere_angle_rad < lo) { /* the lever at a stop holds the motor */
        double stop = r->sphere_angle_rad > hi ? hi : lo, edge = stop + (stop == hi ? b : -b);
        r->sphere_angle_rad = stop;
        r->motor_angle_rad = (edge - r->sphere_angle_at_motor_zero_rad) * r->reduction;
        r->motor_velocity_rad_per_s = 0.0;
    }
}

static void lb_tick(void *ctx) {
    dhcvt_loopback_rig *r = (dhcvt_loopback_rig *)ctx;
    const int n_sub = 10;
    const double h = r->dt_s / n_sub, Jl = r->load_side_inertia_kg_m2, eps = r->friction_smoothing_rad_per_s;
    int i;
    for (i = 0; i < n_sub; ++i) {
        double r0 = ratio_of(r, r->sphere_angle_rad), r1, rm, rdot, w = r->flywheel_velocity_rad_per_s;
        double m, f_in, s_in, f_out, s_out, force, slope, w1;
        mechanism_step(r, h);
        r1 = ratio_of(r, r->sphere_angle_rad);
        rm = 0.5 * (r0 + r1);
        rdot = (r1 - r0) / h;
        m = r->flywheel_inertia_kg_m2 + Jl * rm * rm;
        f_in = friction(w, r->input_coulomb_Nm, r->input_viscous_Nm_s_per_rad, eps, &s_in);
        f_out = friction(rm * w, r->output_coulomb_Nm, r->output_viscous_Nm_s_per_rad, eps, &s_out);
        force = r->drive_torque_Nm - f_in - rm * f_out - Jl * rm * rdot * w;
        slope = s_in + rm * rm * s_out + (Jl * rm * rdot > 0.0 ? Jl * rm * rdot : 0.0);
        w1 = w + h * force / (m + h * slope); /* linearly implicit Euler */
        r->flywheel_angle_rad += 0.5 * h * (w + w1);
        r->load_angle_rad += 0.5 * h * rm * (w + w1);
        r->flywheel_velocity_rad_per_s = w1;
        r->load_velocity_rad_per_s = r1 * w1;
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
