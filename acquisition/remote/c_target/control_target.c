/* The control-step interface (dhcvt_control.h) on the exported target-side control layers.
 *
 * Build the reference target with the files of `dhcvt export --target-c DIR` (dhcvt_target.c/.h,
 * dhcvt_target_params.c/.h, dhcvt_target_layout.h, dhcvt_comp.c/.h) instead of control_minimal.c:
 *   cc -std=c99 -O2 -ffp-contract=off -DDHCVT_TARGET_CONTROL -I DIR dhcvt_endpoint.c dhcvt_wire.c
 *      dhcvt_blocks.c control_target.c hal_loopback.c DIR/dhcvt_target.c DIR/dhcvt_target_params.c
 *      DIR/dhcvt_comp.c -lm
 * The step is the one of dhcvt.acquisition.target (servo, torque abstraction, ratio controller with
 * the compensator and the feed-forwards, the drill, the interlocks) with the documents baked in at
 * export; the control document uploaded at START must carry the same period. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dhcvt_control.h"
#include "dhcvt_target.h"
#include "dhcvt_target_params.h"
#include "dhcvt_wire.h"

/* fault codes of the exported step (dhcvt.acquisition.target.kernel) */
enum { K_FAULT_NONE, K_FAULT_NON_FINITE, K_FAULT_END_STOP, K_FAULT_OVERSPEED, K_FAULT_EXTERNAL, K_FAULT_PHYSICS };

static dhcvt_target_state S; /* the exported step's one state struct */

int dhcvt_control_configure(dhcvt_control *st, const char *doc, size_t len, char *err, size_t errlen) {
    const char *p;
    double period;
    memset(st, 0, sizeof *st);
    if (doc == NULL) {
        snprintf(err, errlen, "no control document uploaded (kind 'control')");
        return -1;
    }
    p = strstr(doc, "\"period_s\"");
    if (p == NULL || (size_t)(p - doc) >= len) {
        snprintf(err, errlen, "control document: period_s missing");
        return -1;
    }
    p += strlen("\"period_s\"");
    while (*p == ' ' || *p == ':') ++p;
    period = strtod(p, NULL);
    if (!(fabs(period - DHCVT_TARGET_PERIOD_S) <= 1e-12 * DHCVT_TARGET_PERIOD_S)) {
        snprintf(err, errlen, "control document: period_s %g differs from the exported control's %g; export the "
                 "control for these documents", period, DHCVT_TARGET_PERIOD_S);
        return -1;
    }
    st->dt_s = DHCVT_TARGET_PERIOD_S;
    dhcvt_target_init(&S);
    return 0;
}

int dhcvt_control_step(dhcvt_control *st, const dhcvt_setpoint *sp, const int64_t counts[3], dhcvt_sample *out) {
    int i, was_safe = S.ci[DHCVT_CI_SAFE] != 0;
    dhcvt_target_step(&S, &dhcvt_target_params, sp, counts[0], counts[1], counts[2], out);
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
