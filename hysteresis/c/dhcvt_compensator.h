/* dhcvt hysteresis compensator, configured at run time: one C form for every family.
 *
 * The streaming inverse of a rate-independent hysteresis model (motor angle -> sphere angle),
 * desired output -> input command, one sample per call, exactly as the compiled Python kernels
 * of dhcvt.hysteresis.play (operation by operation, same order):
 *
 *   DHCVT_INV_ANALYTIC_PI   classical Prandtl-Ishlinskii, analytic inverse from the forward play
 *                           states (Kuhnen 2003; Brokate & Sprekels 1996, sec. 2.5)
 *   DHCVT_INV_ANALYTIC_GPI  generalized PI with symmetric envelopes: u = gamma^-1(PI^-1[y])
 *                           (Al Janaideh, Rakheja & Su 2011)
 *   DHCVT_INV_BRACKETING    any strictly increasing model (modified PI, generalized PI with
 *                           asymmetric envelopes, KP Preisach, classical PI): the next-step map
 *                           solved by a bracket grown from the previous command, then Illinois
 *                           regula falsi to an absolute output tolerance
 *
 * The parameters are not compiled in: dhcvt_comp_config points into a packed layout
 * (dhcvt_layout.h). Channel array P, 8 rows of n (window low, window high, threshold, weight,
 * kappa, hat low, hat peak, hat high: hysteresis.play.pack_channels); Q, 4 rows of n (forward
 * thresholds, forward weights, inverse thresholds, inverse weights) for the analytic inverses;
 * E, 10 values (loading then unloading envelope a0..a4) for the generalized PI. No heap; the
 * caller owns the state. Compile with -ffp-contract=off and without -ffast-math.
 *
 * This is the one C form of the compensator: the target's control step links it (configured
 * from the layout), and hysteresis.codegen (dhcvt export --c) writes it out with a compensator's
 * parameters as static const arrays.
 */
#ifndef DHCVT_COMPENSATOR_H
#define DHCVT_COMPENSATOR_H

#include <stdint.h>

/* Largest number of channels (play operators, KP kernels) a state holds. */
#ifndef DHCVT_COMP_MAX_CHANNELS
#define DHCVT_COMP_MAX_CHANNELS 1024
#endif

enum { DHCVT_INV_NONE = 0, DHCVT_INV_ANALYTIC_PI = 1, DHCVT_INV_ANALYTIC_GPI = 2, DHCVT_INV_BRACKETING = 3 };

typedef struct {
    int32_t inverse;       /* DHCVT_INV_* */
    int32_t n;             /* channels */
    int32_t generalized;   /* 1: generalized PI channels (envelopes E), 0: packed channels P */
    const double *P;       /* 8 x n, row-major */
    const double *Q;       /* 4 x n (analytic inverses), else NULL */
    const double *E;       /* 10 (generalized PI), else NULL */
    double offset;         /* model output offset */
    double u_lo, u_hi;     /* valid input range: commands are clamped to it */
    double tol;            /* bracketing: absolute output tolerance */
    double slope_ref;      /* bracketing: mean loading slope, first step of the bracket search */
    double v_lo, v_hi;     /* analytic GPI: the envelope at the range ends */
} dhcvt_comp_config;

typedef struct {
    double z[DHCVT_COMP_MAX_CHANNELS]; /* forward model play outputs (input units) */
    double u_prev;                     /* last command (NaN: unknown) */
    int32_t clamped;                   /* 1 when the last step clamped the command */
} dhcvt_comp_state;

/* Virgin plant at rest at input_value (clamped to the valid range). */
void dhcvt_comp_reset(const dhcvt_comp_config *c, dhcvt_comp_state *s, double input_value);

/* Command for one period: the input that makes the model output target; advances the state. */
double dhcvt_comp_step(const dhcvt_comp_config *c, dhcvt_comp_state *s, double target);

/* The forward model: input -> modelled output; advances the state. */
double dhcvt_comp_forward_step(const dhcvt_comp_config *c, dhcvt_comp_state *s, double u);

#endif /* DHCVT_COMPENSATOR_H */
