/* The control-step interface (dhcvt_control.h) on the one compiled dhcvt control step.
 *
 * The step (dhcvt_target.c, dhcvt_compensator.c, dhcvt_layout.c of dhcvt/acquisition/target/c,
 * with the generated dhcvt_target_layout.h) is the one the simulator runs in process. It is
 * configured at START from the uploaded layout (document kind 'layout', packed by the host from the
 * control, compensator and friction documents), which dhcvt_layout_check validates first: one binary
 * runs every configuration, and a layout it cannot run is refused with the checker's reason before
 * the rig moves. Build (dhcvt.acquisition.target.cexport.reference_target_command):
 *   cc -std=c99 -O2 -ffp-contract=off -I STEP_DIR dhcvt_endpoint.c dhcvt_wire.c dhcvt_blocks.c
 *      control_target.c hal_loopback.c STEP_DIR/dhcvt_target.c STEP_DIR/dhcvt_compensator.c
 *      STEP_DIR/dhcvt_layout.c -lm
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dhcvt_control.h"
#include "dhcvt_target.h"
#include "dhcvt_wire.h"

/* fault codes of the step (dhcvt.acquisition.target.reference FAULT_*) */
enum { K_FAULT_NONE, K_FAULT_NON_FINITE, K_FAULT_END_STOP, K_FAULT_OVERSPEED, K_FAULT_EXTERNAL, K_FAULT_PHYSICS };

#define LAYOUT_MAX_BYTES (512 * 1024)

static dhcvt_target_state S;                 /* the step's one state struct */
static dhcvt_config C;                       /* points into LAYOUT */
static double LAYOUT[LAYOUT_MAX_BYTES / 8];  /* the validated layout, 8-byte aligned */

int dhcvt_control_configure(dhcvt_control *st, const char *doc, size_t len, const uint8_t *layout, size_t layout_len,
                            char *err, size_t errlen) {
    const char *p;
    char reason[300];
    memset(st, 0, sizeof *st);
    if (layout == NULL || layout_len == 0) {
        snprintf(err, errlen, "no layout uploaded (kind 'layout': the documents packed by the host)");
        return -1;
    }
    if (layout_len > sizeof LAYOUT) {
        snprintf(err, errlen, "layout: %lu bytes exceed the target's %d", (unsigned long)layout_len, LAYOUT_MAX_BYTES);
        return -1;
    }
    memcpy(LAYOUT, layout, layout_len);
    if (dhcvt_layout_load(LAYOUT, layout_len, &C, reason, sizeof reason) != 0) {
        snprintf(err, errlen, "%s", reason);
        return -1;
    }
    if (doc != NULL && (p = strstr(doc, "\"period_s\"")) != NULL && (size_t)(p - doc) < len) {
        double period;
        p += strlen("\"period_s\"");
        while (*p == ' ' || *p == ':') ++p;
        period = strtod(p, NULL);
        if (!(fabs(period - C.kf[DHCVT_KF_DT]) <= 1e-12 * C.kf[DHCVT_KF_DT])) {
            snprintf(err, errlen, "control document: period_s %g differs from the layout's %g", period,
                     C.kf[DHCVT_KF_DT]);
            return -1;
        }
    }
    st->dt_s = C.kf[DHCVT_KF_DT];
    dhcvt_target_init(&S);
    return 0;
}

int dhcvt_control_step(dhcvt_control *st, const dhcvt_setpoint *sp, const int64_t counts[3], dhcvt_sample *out) {
    int i, was_safe = S.ci[DHCVT_CI_SAFE] != 0;
    dhcvt_target_step(&S, &C, sp, counts[0], counts[1], counts[2], out);
    for (i = 0; i < 20; ++i) out->truth[i] = NAN;
    st->started = 1;
    if (!was_safe && S.ci[DHCVT_CI_SAFE] != 0) {
        long long code = (long long)S.ci[DHCVT_CI_FAULT];
        double value = S.cf[DHCVT_CF_FAULT_VALUE];
        const char *what = code == K_FAULT_END_STOP ? "end_stop: estimated sphere angle (rad)"
                           : code == K_FAULT_OVERSPEED ? "overspeed: flywheel speed (rad/s)"
                           : code == K_FAULT_NON_FINITE ? "non_finite: motor torque (N·m)" : "fault";
        st->safe = 1;
        snprintf(st->fault_text, sizeof st->fault_text, "interlock %s %.6g at target period %lld", what, value,
                 (long long)sp->period);
        return FAULT_INTERLOCK;
    }
    return FAULT_NONE;
}

void dhcvt_control_safe(dhcvt_control *st, const char *reason) {
    if (!st->safe) {
        st->safe = 1;
        if (reason != NULL && st->fault_text[0] == '\0') snprintf(st->fault_text, sizeof st->fault_text, "%s", reason);
    }
    dhcvt_target_enter_safe_state(&S, K_FAULT_EXTERNAL);
}
