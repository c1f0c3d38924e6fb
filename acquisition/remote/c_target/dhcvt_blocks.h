/* Set-point and sample rows of the C reference target, and their wire descriptions.
 *
 * The layouts are acquisition.target.blocks.SETPOINT_DTYPE and SAMPLE_DTYPE (field for field, in
 * order; a test compares the handshake's descriptions with them). A row travels packed and
 * little-endian; the C structs below are only the in-memory form. */
#ifndef DHCVT_BLOCKS_H
#define DHCVT_BLOCKS_H

#include <stddef.h>
#include <stdint.h>

enum { MODE_HOLD = 0, MODE_MOTOR_ANGLE = 1, MODE_RATIO = 2, MODE_LOAD_ANGLE = 3 };
enum { DRIVE_OFF = 0, DRIVE_TORQUE = 1, DRIVE_SPEED = 2, DRIVE_FRICTION_FF = 3 };
#define SAMPLE_STATUS_SAFE 1
#define SAMPLE_STATUS_SATURATED 2
#define N_TRUTH 20

/* the row structs of the one control step (the same layouts) */
#include "dhcvt_target.h"

typedef struct {
    const char *name;
    char kind;   /* 'i' signed integer, 'f' float */
    int nbytes;  /* 4 or 8 */
    size_t offset;
} dhcvt_field;

extern const dhcvt_field DHCVT_SETPOINT_FIELDS[];
extern const int DHCVT_N_SETPOINT_FIELDS;
extern const dhcvt_field DHCVT_SAMPLE_FIELDS[];
extern const int DHCVT_N_SAMPLE_FIELDS;

int dhcvt_row_bytes(const dhcvt_field *fields, int n);
void dhcvt_pack_row(uint8_t *out, const void *row, const dhcvt_field *fields, int n);
void dhcvt_unpack_row(void *row, const uint8_t *in, const dhcvt_field *fields, int n);
/* '[["period","<i8"],...]' into buf; returns the length written. */
int dhcvt_describe_fields(char *buf, size_t size, const dhcvt_field *fields, int n);

#endif
