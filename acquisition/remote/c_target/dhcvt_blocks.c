/* Row layouts and their packing (see dhcvt_blocks.h). */
#include "dhcvt_blocks.h"

#include <stdio.h>
#include <string.h>

#include "dhcvt_wire.h"

#define SPF(name, kind, nb) {#name, kind, nb, offsetof(dhcvt_setpoint, name)}
#define SMF(name, kind, nb) {#name, kind, nb, offsetof(dhcvt_sample, name)}
#define TRUTH(i, name) {"truth_" name, 'f', 8, offsetof(dhcvt_sample, truth) + (i) * sizeof(double)}

const dhcvt_field DHCVT_SETPOINT_FIELDS[] = {
    SPF(period, 'i', 8), SPF(control_mode, 'i', 4), SPF(drive_mode, 'i', 4), SPF(flags, 'i', 4),
    SPF(phase_index, 'i', 4), SPF(motor_angle_ref_rad, 'f', 8), SPF(ratio_ref, 'f', 8), SPF(ref_blend, 'f', 8),
    SPF(load_angle_ref_rad, 'f', 8), SPF(load_accel_ref_rad_per_s2, 'f', 8), SPF(drive_torque_Nm, 'f', 8),
    SPF(flywheel_speed_ref_rad_per_s, 'f', 8)};
const int DHCVT_N_SETPOINT_FIELDS = (int)(sizeof DHCVT_SETPOINT_FIELDS / sizeof DHCVT_SETPOINT_FIELDS[0]);

const dhcvt_field DHCVT_SAMPLE_FIELDS[] = {
    SMF(period, 'i', 8), SMF(flywheel_counts, 'i', 8), SMF(load_counts, 'i', 8), SMF(motor_counts, 'i', 8),
    SMF(control_mode, 'i', 4), SMF(drive_mode, 'i', 4), SMF(phase_index, 'i', 4), SMF(status, 'i', 4),
    SMF(motor_torque_Nm, 'f', 8), SMF(drive_torque_Nm, 'f', 8), SMF(motor_angle_cmd_rad, 'f', 8),
    SMF(ratio_desired, 'f', 8), SMF(load_angle_ref_rad, 'f', 8), SMF(servo_torque_Nm, 'f', 8),
    SMF(flywheel_velocity_est_rad_per_s, 'f', 8), SMF(load_velocity_est_rad_per_s, 'f', 8),
    SMF(motor_velocity_est_rad_per_s, 'f', 8), SMF(motor_angle_rad, 'f', 8), SMF(load_angle_from_start_rad, 'f', 8),
    SMF(ratio_measured, 'f', 8),
    TRUTH(0, "sphere_angle_rad"), TRUTH(1, "sphere_velocity_rad_per_s"), TRUTH(2, "ratio"),
    TRUTH(3, "flywheel_angle_rad"), TRUTH(4, "flywheel_velocity_rad_per_s"), TRUTH(5, "load_angle_rad"),
    TRUTH(6, "load_velocity_rad_per_s"), TRUTH(7, "fixed_hemisphere_velocity_rad_per_s"),
    TRUTH(8, "motor_angle_rad"), TRUTH(9, "motor_velocity_rad_per_s"), TRUTH(10, "motor_torque_applied_Nm"),
    TRUTH(11, "drive_torque_applied_Nm"), TRUTH(12, "input_friction_torque_Nm"),
    TRUTH(13, "output_friction_torque_Nm"), TRUTH(14, "contact_friction_torque_Nm"),
    TRUTH(15, "transmission_torque_Nm"), TRUTH(16, "kinetic_energy_J"), TRUTH(17, "spring_energy_J"),
    TRUTH(18, "dissipated_energy_J"), TRUTH(19, "drive_work_J")};
const int DHCVT_N_SAMPLE_FIELDS = (int)(sizeof DHCVT_SAMPLE_FIELDS / sizeof DHCVT_SAMPLE_FIELDS[0]);

int dhcvt_row_bytes(const dhcvt_field *fields, int n) {
    int i, total = 0;
    for (i = 0; i < n; ++i) total += fields[i].nbytes;
    return total;
}

void dhcvt_pack_row(uint8_t *out, const void *row, const dhcvt_field *fields, int n) {
    const unsigned char *base = (const unsigned char *)row;
    int i;
    for (i = 0; i < n; ++i) {
        const dhcvt_field *f = &fields[i];
        if (f->kind == 'f') {
            double v;
            memcpy(&v, base + f->offset, sizeof v);
            put_le_f64(out, v);
        } else if (f->nbytes == 8) {
            int64_t v;
            memcpy(&v, base + f->offset, sizeof v);
            put_le(out, (uint64_t)v, 8);
        } else {
            int32_t v;
            memcpy(&v, base + f->offset, sizeof v);
            put_le(out, (uint64_t)(uint32_t)v, 4);
        }
        out += f->nbytes;
    }
}

void dhcvt_unpack_row(void *row, const uint8_t *in, const dhcvt_field *fields, int n) {
    unsigned char *base = (unsigned char *)row;
    int i;
    for (i = 0; i < n; ++i) {
        const dhcvt_field *f = &fields[i];
        if (f->kind == 'f') {
            double v = get_le_f64(in);
            memcpy(base + f->offset, &v, sizeof v);
        } else if (f->nbytes == 8) {
            int64_t v = (int64_t)get_le(in, 8);
            memcpy(base + f->offset, &v, sizeof v);
        } else {
            int32_t v = (int32_t)(uint32_t)get_le(in, 4);
            memcpy(base + f->offset, &v, sizeof v);
        }
        in += f->nbytes;
    }
}

int dhcvt_describe_fields(char *buf, size_t size, const dhcvt_field *fields, int n) {
    int i, len = snprintf(buf, size, "[");
    for (i = 0; i < n && len > 0 && (size_t)len < size; ++i)
        len += snprintf(buf + len, size - (size_t)len, "%s[\"%s\",\"<%c%d\"]", i ? "," : "", fields[i].name,
                        fields[i].kind, fields[i].nbytes);
    if (len > 0 && (size_t)len < size) len += snprintf(buf + len, size - (size_t)len, "]");
    return len;
}
