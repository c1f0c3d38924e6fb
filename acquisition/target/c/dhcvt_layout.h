/* dhcvt packed layout: every document the control step runs, in one binary block.
 *
 * The host packs the control document (gains, limits, interlocks, encoders, kinematics), the
 * compensator document (any hysteresis family and its inverse), the friction feed-forwards and
 * the ratio feedback into one layout (dhcvt.acquisition.target.layout.pack_documents); the
 * in-process simulator and the C target load the same bytes. Little-endian, 8-byte aligned:
 *
 *   header   char magic[8] "DHCVTLAY"; uint32 schema, total_bytes, n_ki, n_kf, family,
 *            inverse, n_channels, n_envelope                                   (40 bytes)
 *   int64    ki[n_ki]        integer constants (DHCVT_KI_*, dhcvt_target_layout.h)
 *   double   kf[n_kf]        float constants (DHCVT_KF_*, DHCVT_RC_*)
 *   compensator (family != 0):
 *   double   scalars[8]      offset, input low, input high, tolerance, slope_ref, v_lo, v_hi, 0
 *   double   P[8][n]         channels (dhcvt_compensator.h)
 *   double   Q[4][n]         analytic inverses only
 *   double   E[n_envelope]   generalized PI only (10)
 *
 * dhcvt_layout_check validates a layout before anything runs it (schema version, sizes, family
 * and inverse known and consistent, no NaN, finite where a value must be, ranges such as a
 * positive inverse slope) and writes a one-line reason; dhcvt_layout_load points a config into
 * the buffer (no copy, no heap: the buffer must outlive the config).
 */
#ifndef DHCVT_LAYOUT_H
#define DHCVT_LAYOUT_H

#include <stddef.h>
#include <stdint.h>
#include "dhcvt_compensator.h"

#define DHCVT_LAYOUT_MAGIC "DHCVTLAY"
#define DHCVT_LAYOUT_SCHEMA 1
#define DHCVT_LAYOUT_HEADER_BYTES 40

enum {
    DHCVT_FAMILY_NONE = 0,
    DHCVT_FAMILY_CLASSICAL_PI = 1,
    DHCVT_FAMILY_MODIFIED_PI = 2,
    DHCVT_FAMILY_GENERALIZED_PI = 3,
    DHCVT_FAMILY_KP_PREISACH = 4
};

typedef struct {
    const int64_t *ki;
    const double *kf;
    int32_t family;
    dhcvt_comp_config comp;
} dhcvt_config;

/* 0 when the layout can run; else nonzero and a one-line reason in reason[0..reason_len). */
int dhcvt_layout_check(const void *layout, size_t n_bytes, char *reason, size_t reason_len);

/* dhcvt_layout_check, then the config points into the layout. */
int dhcvt_layout_load(const void *layout, size_t n_bytes, dhcvt_config *config, char *reason, size_t reason_len);

#endif /* DHCVT_LAYOUT_H */
