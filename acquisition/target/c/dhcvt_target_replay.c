/* Replay recorded inputs through the C control step (dhcvt_target.c with baked parameters).
 *
 * usage: dhcvt_target_replay SETPOINTS.bin COUNTS.bin SAMPLES.bin
 *   SETPOINTS.bin  n rows of dhcvt_setpoint (the numpy SETPOINT_DTYPE layout)
 *   COUNTS.bin     n rows of 3 int64: flywheel, load, motor raw counters
 *   SAMPLES.bin    written: n rows of dhcvt_sample (SAMPLE_DTYPE layout, truth NaN)
 * The state is one static struct; rows are processed one at a time (no heap).
 */
#include <math.h>
#include <stdio.h>
#include "dhcvt_target.h"
#include "dhcvt_target_params.h"

static dhcvt_target_state state;

int main(int argc, char **argv)
{
    FILE *fs, *fc, *fo;
    dhcvt_setpoint sp;
    int64_t counts[3];
    dhcvt_sample out;
    long n = 0;
    int j;
    if (argc != 4) {
        fprintf(stderr, "usage: %s SETPOINTS.bin COUNTS.bin SAMPLES.bin\n", argv[0]);
        return 2;
    }
    fs = fopen(argv[1], "rb");
    fc = fopen(argv[2], "rb");
    fo = fopen(argv[3], "wb");
    if (!fs || !fc || !fo) {
        fprintf(stderr, "%s: cannot open the files\n", argv[0]);
        return 2;
    }
    dhcvt_target_init(&state);
    while (fread(&sp, sizeof sp, 1, fs) == 1) {
        if (fread(counts, sizeof counts, 1, fc) != 1) {
            fprintf(stderr, "%s: COUNTS.bin shorter than SETPOINTS.bin (row %ld)\n", argv[0], n);
            return 1;
        }
        for (j = 0; j < 20; ++j) out.truth[j] = NAN;
        dhcvt_target_step(&state, &dhcvt_target_params, &sp, counts[0], counts[1], counts[2], &out);
        fwrite(&out, sizeof out, 1, fo);
        ++n;
    }
    fclose(fs);
    fclose(fc);
    fclose(fo);
    return 0;
}
