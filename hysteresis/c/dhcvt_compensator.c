/* dhcvt hysteresis compensator configured at run time (see dhcvt_compensator.h). Written from
 * dhcvt/hysteresis/play.py: the same operations in the same order. */
#include <math.h>
#include "dhcvt_compensator.h"

#define ROW(k) (c->P + (k) * c->n)
#define QROW(k) (c->Q + (k) * c->n)

/* play operator: z_k = max(x - r, min(x + r, z_{k-1})) (Brokate & Sprekels 1996, ch. 2) */
static double play(double x, double r, double z)
{
    double a = x + r, b;
    if (z < a) a = z;
    b = x - r;
    if (a > b) return a;
    return b;
}

static double clip(double u, double lo, double hi)
{
    if (u < lo) return lo;
    if (u > hi) return hi;
    return u;
}

/* piecewise-linear hat: 0 outside [a, b], 1 at p; an infinite a (b) makes it 1 below (above) p */
static double hat(double u, double a, double p, double b)
{
    if (u <= p) {
        if (a == -INFINITY) return 1.0;
        if (u <= a) return 0.0;
        return (u - a) / (p - a);
    }
    if (b == INFINITY) return 1.0;
    if (u >= b) return 0.0;
    return (b - u) / (b - p);
}

/* envelope a0 tanh(a1 u + a2) + a3 when a0 != 0, else a3 + a4 u (Al Janaideh, Rakheja & Su 2011) */
static double envelope(double u, const double *e)
{
    if (e[0] != 0.0) return e[0] * tanh(e[1] * u + e[2]) + e[3];
    return e[3] + e[4] * u;
}

static double envelope_inverse(double v, const double *e)
{
    if (e[0] != 0.0) return (atanh((v - e[3]) / e[0]) - e[2]) / e[1];
    return (v - e[3]) / e[4];
}

/* generalized play: max(gamma_l(u) - r, min(gamma_r(u) + r, z)) */
static double gplay(double gl, double gr, double r, double z)
{
    double a = gr + r, b;
    if (z < a) a = z;
    b = gl - r;
    if (a > b) return a;
    return b;
}

void dhcvt_comp_reset(const dhcvt_comp_config *c, dhcvt_comp_state *s, double input_value)
{
    int i;
    double u0 = clip(input_value, c->u_lo, c->u_hi);
    if (c->generalized) {
        double gl = envelope(u0, c->E), gr = envelope(u0, c->E + 5), m = 0.5 * (gl + gr);
        s->z[0] = m;
        for (i = 1; i < c->n; ++i) s->z[i] = gplay(gl, gr, ROW(2)[i], m);
    } else {
        for (i = 0; i < c->n; ++i) s->z[i] = clip(u0, ROW(0)[i] + ROW(2)[i], ROW(1)[i] - ROW(2)[i]);
    }
    s->u_prev = u0;
    s->clamped = 0;
}

/* next-step map: the output if the next input were u, state unchanged (play._any_next_output) */
static double next_output(const dhcvt_comp_config *c, const dhcvt_comp_state *s, double u)
{
    int i;
    double sum;
    if (c->generalized) {
        double gl = envelope(u, c->E), gr = envelope(u, c->E + 5);
        sum = ROW(3)[0] * (0.5 * (gl + gr));
        for (i = 1; i < c->n; ++i) sum += ROW(3)[i] * gplay(gl, gr, ROW(2)[i], s->z[i]);
        return c->offset + sum;
    } else {
        /* consecutive channels with the same hat share one evaluation of it */
        double ha = NAN, hp = NAN, hb = NAN, h = 1.0;
        sum = 0.0;
        for (i = 0; i < c->n; ++i) {
            double x = clip(u, ROW(0)[i], ROW(1)[i]);
            double zc = play(x, ROW(2)[i], s->z[i]);
            if (ROW(5)[i] != ha || ROW(6)[i] != hp || ROW(7)[i] != hb) {
                ha = ROW(5)[i]; hp = ROW(6)[i]; hb = ROW(7)[i];
                h = hat(u, ha, hp, hb);
            }
            sum += ROW(3)[i] * ((zc - ROW(4)[i] * u) * h);
        }
        return c->offset + sum;
    }
}

static void commit(const dhcvt_comp_config *c, dhcvt_comp_state *s, double u)
{
    int i;
    if (c->generalized) {
        double gl = envelope(u, c->E), gr = envelope(u, c->E + 5);
        s->z[0] = 0.5 * (gl + gr);
        for (i = 1; i < c->n; ++i) s->z[i] = gplay(gl, gr, ROW(2)[i], s->z[i]);
    } else {
        for (i = 0; i < c->n; ++i) s->z[i] = play(clip(u, ROW(0)[i], ROW(1)[i]), ROW(2)[i], s->z[i]);
    }
}

double dhcvt_comp_forward_step(const dhcvt_comp_config *c, dhcvt_comp_state *s, double u)
{
    double y = next_output(c, s, u);
    commit(c, s, u);
    s->u_prev = u;
    return y;
}

/* Illinois regula falsi on a bracket [a, b] with fa < 0 < fb (residuals f - target) */
static double illinois(const dhcvt_comp_config *c, const dhcvt_comp_state *s, double target,
                       double a, double fa, double b, double fb)
{
    double m, fm;
    int side = 0, it;
    for (it = 0; it < 200; ++it) {
        m = (a * fb - b * fa) / (fb - fa);
        if (!(m > a && m < b)) {
            m = 0.5 * (a + b);
            if (!(m > a && m < b)) break;
        }
        fm = next_output(c, s, m) - target;
        if (fm == 0.0 || fabs(fm) <= c->tol) return m;
        if (fm < 0.0) {
            a = m; fa = fm;
            if (side == -1) fb *= 0.5;
            side = -1;
        } else {
            b = m; fb = fm;
            if (side == 1) fa *= 0.5;
            side = 1;
        }
    }
    /* bracket collapsed to adjacent doubles: the end with the smaller residual */
    if (-fa <= fb) return a;
    return b;
}

/* play._bracket_solve: bracket grown from the previous command, steps |f0|/slope_ref x 1, 4, 16.. */
static double bracket_solve(const dhcvt_comp_config *c, dhcvt_comp_state *s, double target)
{
    const double tol = c->tol, u_lo = c->u_lo, u_hi = c->u_hi;
    double u_prev = s->u_prev, a, fa, b, fb, h, f0, f_lo, f_hi;
    if (u_prev == u_prev && u_prev >= u_lo && u_prev <= u_hi) {
        f0 = next_output(c, s, u_prev) - target;
        if (f0 == 0.0) { s->clamped = 0; return u_prev; }
        h = fabs(f0) / c->slope_ref;
        a = u_prev; fa = f0;
        if (f0 < 0.0) {
            for (;;) {
                b = a + h;
                if (b >= u_hi) b = u_hi;
                fb = next_output(c, s, b) - target;
                if (fb >= 0.0) break;
                if (b == u_hi) { s->clamped = -fb > tol; return u_hi; }
                a = b; fa = fb;
                h *= 4.0;
            }
            s->clamped = 0;
            if (fb == 0.0) return b;
            return illinois(c, s, target, a, fa, b, fb);
        }
        b = a; fb = fa;
        for (;;) {
            a = b - h;
            if (a <= u_lo) a = u_lo;
            fa = next_output(c, s, a) - target;
            if (fa <= 0.0) break;
            if (a == u_lo) { s->clamped = fa > tol; return u_lo; }
            b = a; fb = fa;
            h *= 4.0;
        }
        s->clamped = 0;
        if (fa == 0.0) return a;
        return illinois(c, s, target, a, fa, b, fb);
    }
    f_lo = next_output(c, s, u_lo) - target;
    if (f_lo >= 0.0) { s->clamped = f_lo > tol; return u_lo; }
    f_hi = next_output(c, s, u_hi) - target;
    if (f_hi <= 0.0) { s->clamped = -f_hi > tol; return u_hi; }
    s->clamped = 0;
    return illinois(c, s, target, u_lo, f_lo, u_hi, f_hi);
}

/* play._analytic_solve: u = sum_i w'_i F_{r'_i}[y - offset] from the inverse play states
 * z'_i = W_i z_i + sum_{j>i} w_j z_j, W_i = sum_{j<=i} w_j, clamped to [lo, hi] */
static double analytic_solve(const dhcvt_comp_config *c, dhcvt_comp_state *s, double target,
                             double lo, double hi)
{
    double after[DHCVT_COMP_MAX_CHANNELS];
    double v = target - c->offset, s_after = 0.0, W = 0.0, u = 0.0;
    int i;
    for (i = c->n - 1; i >= 0; --i) {
        after[i] = s_after;
        s_after += QROW(1)[i] * s->z[i];
    }
    for (i = 0; i < c->n; ++i) {
        double zi_inv;
        W += QROW(1)[i];
        zi_inv = W * s->z[i] + after[i];
        u += QROW(3)[i] * play(v, QROW(2)[i], zi_inv);
    }
    if (u < lo) { s->clamped = 1; return lo; }
    if (u > hi) { s->clamped = 1; return hi; }
    s->clamped = 0;
    return u;
}

static void analytic_commit(const dhcvt_comp_config *c, dhcvt_comp_state *s, double u)
{
    int i;
    for (i = 0; i < c->n; ++i) s->z[i] = play(u, QROW(0)[i], s->z[i]);
}

double dhcvt_comp_step(const dhcvt_comp_config *c, dhcvt_comp_state *s, double target)
{
    double u, v;
    if (c->inverse == DHCVT_INV_ANALYTIC_PI) {
        u = analytic_solve(c, s, target, c->u_lo, c->u_hi);
        analytic_commit(c, s, u);
    } else if (c->inverse == DHCVT_INV_ANALYTIC_GPI) {
        v = analytic_solve(c, s, target, c->v_lo, c->v_hi);
        if (v <= c->v_lo) u = c->u_lo;
        else if (v >= c->v_hi) u = c->u_hi;
        else u = clip(envelope_inverse(v, c->E), c->u_lo, c->u_hi);
        analytic_commit(c, s, v);
    } else {
        u = bracket_solve(c, s, target);
        commit(c, s, u);
    }
    s->u_prev = u;
    return u;
}
