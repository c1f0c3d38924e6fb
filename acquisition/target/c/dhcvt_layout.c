/* dhcvt packed layout: validation and loading (see dhcvt_layout.h). */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "dhcvt_layout.h"
#include "dhcvt_target_layout.h"

#define FAIL(...) do { if (reason && reason_len) snprintf(reason, reason_len, __VA_ARGS__); return 1; } while (0)

static const char *const FAMILY_NAMES[] = {"none", "classical PI", "modified PI", "generalized PI", "KP Preisach"};
static const char *const P_ROWS[] = {"window low", "window high", "threshold", "weight", "kappa", "hat low",
                                     "hat peak", "hat high"};

static uint32_t u32(const unsigned char *b, int offset)
{
    uint32_t v;
    memcpy(&v, b + offset, sizeof v);
    return v;
}

typedef struct {
    uint32_t schema, total, n_ki, n_kf, family, inverse, n, n_env;
} header_t;

static size_t expected_bytes(const header_t *h)
{
    size_t n = (size_t)h->n, bytes = DHCVT_LAYOUT_HEADER_BYTES + 8u * ((size_t)h->n_ki + h->n_kf);
    if (h->family == DHCVT_FAMILY_NONE) return bytes;
    bytes += 8u * (8u + 8u * n + (size_t)h->n_env);
    if (h->inverse == DHCVT_INV_ANALYTIC_PI || h->inverse == DHCVT_INV_ANALYTIC_GPI) bytes += 8u * 4u * n;
    return bytes;
}

int dhcvt_layout_check(const void *layout, size_t n_bytes, char *reason, size_t reason_len)
{
    const unsigned char *b = (const unsigned char *)layout;
    const int64_t *ki;
    const double *kf, *sc, *P, *Q = NULL, *E = NULL;
    header_t h;
    size_t n, i, r;
    if (reason && reason_len) reason[0] = '\0';
    if (layout == NULL || n_bytes < DHCVT_LAYOUT_HEADER_BYTES)
        FAIL("layout: %lu bytes, shorter than its %d-byte header", (unsigned long)n_bytes, DHCVT_LAYOUT_HEADER_BYTES);
    if (((uintptr_t)layout) % 8u != 0) FAIL("layout: buffer not 8-byte aligned");
    if (memcmp(b, DHCVT_LAYOUT_MAGIC, 8) != 0) FAIL("layout: not a dhcvt layout (magic bytes differ)");
    h.schema = u32(b, 8); h.total = u32(b, 12); h.n_ki = u32(b, 16); h.n_kf = u32(b, 20);
    h.family = u32(b, 24); h.inverse = u32(b, 28); h.n = u32(b, 32); h.n_env = u32(b, 36);
    if (h.schema != DHCVT_LAYOUT_SCHEMA)
        FAIL("layout: schema version %u; this target runs schema version %d", (unsigned)h.schema, DHCVT_LAYOUT_SCHEMA);
    if (h.n_ki != DHCVT_N_KI || h.n_kf != DHCVT_N_KF)
        FAIL("layout: %u integer and %u float constants; this target expects %d and %d", (unsigned)h.n_ki,
             (unsigned)h.n_kf, DHCVT_N_KI, DHCVT_N_KF);
    if (h.family > DHCVT_FAMILY_KP_PREISACH)
        FAIL("compensator: unknown model family %u (known: 0 none, 1 classical PI, 2 modified PI, 3 generalized PI, "
             "4 KP Preisach)", (unsigned)h.family);
    if (h.family == DHCVT_FAMILY_NONE) {
        if (h.inverse != DHCVT_INV_NONE || h.n != 0 || h.n_env != 0)
            FAIL("compensator: family none with inverse %u, %u channels, %u envelope values; expected 0, 0, 0",
                 (unsigned)h.inverse, (unsigned)h.n, (unsigned)h.n_env);
    } else {
        if (h.inverse < DHCVT_INV_ANALYTIC_PI || h.inverse > DHCVT_INV_BRACKETING)
            FAIL("compensator: unknown inverse %u (known: 1 analytic PI, 2 analytic generalized PI, 3 bracketing)",
                 (unsigned)h.inverse);
        if (h.inverse == DHCVT_INV_ANALYTIC_PI && h.family != DHCVT_FAMILY_CLASSICAL_PI)
            FAIL("compensator: the analytic PI inverse runs the classical PI only, not the %s", FAMILY_NAMES[h.family]);
        if (h.inverse == DHCVT_INV_ANALYTIC_GPI && h.family != DHCVT_FAMILY_GENERALIZED_PI)
            FAIL("compensator: the analytic generalized-PI inverse runs the generalized PI only, not the %s",
                 FAMILY_NAMES[h.family]);
        if (h.n < 1 || h.n > DHCVT_COMP_MAX_CHANNELS)
            FAIL("compensator: %u channels; expected 1 to %d", (unsigned)h.n, DHCVT_COMP_MAX_CHANNELS);
        if (h.n_env != (h.family == DHCVT_FAMILY_GENERALIZED_PI ? 10u : 0u))
            FAIL("compensator: %u envelope values for the %s; expected %u", (unsigned)h.n_env, FAMILY_NAMES[h.family],
                 h.family == DHCVT_FAMILY_GENERALIZED_PI ? 10u : 0u);
    }
    if (h.total != n_bytes || expected_bytes(&h) != n_bytes)
        FAIL("layout: %lu bytes received, header says %u, its sizes need %lu", (unsigned long)n_bytes,
             (unsigned)h.total, (unsigned long)expected_bytes(&h));
    ki = (const int64_t *)(b + DHCVT_LAYOUT_HEADER_BYTES);
    kf = (const double *)(ki + h.n_ki);
    for (i = 0; i < 3; ++i) {
        int64_t mod = ki[2 * i], half = ki[2 * i + 1];
        if (mod < 2 || mod > ((int64_t)1 << 62) || half != mod / 2)
            FAIL("control: encoder %lu counter modulus %lld (half %lld); expected 2 to 2^62 and half = modulus / 2",
                 (unsigned long)i, (long long)mod, (long long)half);
    }
    if (ki[DHCVT_KI_COMP_KIND] != (int64_t)h.inverse)
        FAIL("layout: compensator kind %lld in the constants, %u in the header", (long long)ki[DHCVT_KI_COMP_KIND],
             (unsigned)h.inverse);
    for (i = 0; i < DHCVT_N_KF; ++i)
        if (isnan(kf[i])) FAIL("control: constant %s is NaN", dhcvt_kf_names[i]);
    if (!(kf[DHCVT_KF_DT] > 0.0 && isfinite(kf[DHCVT_KF_DT]))) FAIL("control: period_s %g; expected finite > 0", kf[DHCVT_KF_DT]);
    if (!(isfinite(kf[DHCVT_KF_N]) && kf[DHCVT_KF_N] != 0.0))
        FAIL("control: motor-to-sphere reduction %g; expected finite and nonzero", kf[DHCVT_KF_N]);
    if (!(kf[DHCVT_KF_SAFE_TORQUE] >= 0.0 && isfinite(kf[DHCVT_KF_SAFE_TORQUE])))
        FAIL("control: safe_motor_torque_limit_Nm %g; expected finite >= 0", kf[DHCVT_KF_SAFE_TORQUE]);
    if (!(kf[DHCVT_KF_SPH_MIN] < kf[DHCVT_KF_SPH_MAX]))
        FAIL("control: sphere angle end stops [%g, %g] rad; expected low < high", kf[DHCVT_KF_SPH_MIN], kf[DHCVT_KF_SPH_MAX]);
    if (h.family == DHCVT_FAMILY_NONE) return 0;
    n = h.n;
    sc = kf + h.n_kf;
    P = sc + 8;
    if (h.inverse != DHCVT_INV_BRACKETING) Q = P + 8 * n;
    if (h.n_env) E = P + 8 * n + (Q ? 4 * n : 0);
    for (i = 0; i < 8; ++i)
        if (!isfinite(sc[i]) && i != 7) {
            static const char *const names[] = {"offset", "input low", "input high", "tolerance", "slope_ref",
                                                "v_lo", "v_hi"};
            FAIL("compensator: %s is %g; expected a finite value", names[i], sc[i]);
        }
    if (!(sc[1] < sc[2])) FAIL("compensator: valid input range [%g, %g]; expected low < high", sc[1], sc[2]);
    if (h.inverse == DHCVT_INV_BRACKETING && !(sc[3] > 0.0 && sc[4] > 0.0))
        FAIL("compensator: bracketing tolerance %g and reference slope %g; expected both > 0", sc[3], sc[4]);
    if (h.inverse == DHCVT_INV_ANALYTIC_GPI && !(sc[5] < sc[6]))
        FAIL("compensator: envelope range [%g, %g]; expected low < high", sc[5], sc[6]);
    for (r = 0; r < 8; ++r)
        for (i = 0; i < n; ++i) {
            double v = P[r * n + i];
            int may_be_infinite = r == 0 || r == 1 || r == 5 || r == 7;
            if (isnan(v) || (!may_be_infinite && !isfinite(v)))
                FAIL("compensator: channel %lu %s is %g; expected a finite value", (unsigned long)i, P_ROWS[r], v);
            if (r == 2 && v < 0.0) FAIL("compensator: channel %lu threshold %g; expected >= 0", (unsigned long)i, v);
        }
    if (Q) {
        double W = 0.0;
        for (i = 0; i < 4 * n; ++i)
            if (!isfinite(Q[i])) FAIL("compensator: inverse parameter %lu is %g; expected a finite value", (unsigned long)i, Q[i]);
        for (i = 0; i < n; ++i) {
            W += Q[n + i];
            if (!(W > 0.0)) FAIL("compensator: loading slope W_%lu = %g; expected > 0 (invertible model)", (unsigned long)i, W);
        }
        if (!(Q[3 * n] > 0.0)) FAIL("compensator: inverse slope w'_0 = %g; expected > 0", Q[3 * n]);
    }
    if (E) {
        for (i = 0; i < 10; ++i)
            if (!isfinite(E[i])) FAIL("compensator: envelope value %lu is %g; expected a finite value", (unsigned long)i, E[i]);
        for (i = 0; i < 2; ++i) {
            const double *e = E + 5 * i;
            double slope = e[0] != 0.0 ? e[0] * e[1] : e[4];
            if (!(slope > 0.0))
                FAIL("compensator: %s envelope slope %g; expected > 0 (an increasing envelope)", i ? "unloading" : "loading",
                     slope);
        }
    }
    return 0;
}

int dhcvt_layout_load(const void *layout, size_t n_bytes, dhcvt_config *config, char *reason, size_t reason_len)
{
    const unsigned char *b = (const unsigned char *)layout;
    const double *sc;
    size_t n;
    if (dhcvt_layout_check(layout, n_bytes, reason, reason_len) != 0) return 1;
    memset(config, 0, sizeof *config);
    config->ki = (const int64_t *)(b + DHCVT_LAYOUT_HEADER_BYTES);
    config->kf = (const double *)(config->ki + DHCVT_N_KI);
    config->family = (int32_t)u32(b, 24);
    config->comp.inverse = (int32_t)u32(b, 28);
    if (config->family == DHCVT_FAMILY_NONE) return 0;
    n = u32(b, 32);
    sc = config->kf + DHCVT_N_KF;
    config->comp.n = (int32_t)n;
    config->comp.generalized = config->family == DHCVT_FAMILY_GENERALIZED_PI;
    config->comp.offset = sc[0];
    config->comp.u_lo = sc[1];
    config->comp.u_hi = sc[2];
    config->comp.tol = sc[3];
    config->comp.slope_ref = sc[4];
    config->comp.v_lo = sc[5];
    config->comp.v_hi = sc[6];
    config->comp.P = sc + 8;
    if (config->comp.inverse != DHCVT_INV_BRACKETING) config->comp.Q = config->comp.P + 8 * n;
    if (config->comp.generalized) config->comp.E = config->comp.P + 8 * n + (config->comp.Q ? 4 * n : 0);
    return 0;
}
