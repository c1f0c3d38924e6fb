/* Replay recorded inputs through the C control step, configured from a packed layout.
 *
 * usage: dhcvt_target_replay LAYOUT.bin SETPOINTS.bin COUNTS.bin SAMPLES.bin
 *   LAYOUT.bin     the documents packed by dhcvt.acquisition.target.layout.pack_documents
 *   SETPOINTS.bin  n rows of dhcvt_setpoint (the numpy SETPOINT_DTYPE layout)
 *   COUNTS.bin     n rows of 3 int64: flywheel, load, motor raw counters
 *   SAMPLES.bin    written: n rows of dhcvt_sample (SAMPLE_DTYPE layout, truth NaN)
 * A layout the validator refuses: its one-line reason on stderr, exit status 3.
 * The state and the layout are static (no heap); rows are processed one at a time.
 */
#include <math.h>
#include <stdio.h>
#include "dhcvt_target.h"

#define MAX_LAYOUT_DOUBLES (1 << 17) /* 1 MiB */

static dhcvt_target_state state;
static double layout[MAX_LAYOUT_DOUBLES]; /* 8-byte aligned */

int main(int argc, char **argv)
{
    FILE *fl, *fs, *fc, *fo;
    dhcvt_setpoint sp;
    dhcvt_config config;
    int64_t counts[3];
    dhcvt_sample out;
    size_t n_bytes;
    char reason[512];
    long n = 0;
    int j;
    if (argc != 5) {
        fprintf(stderr, "usage: %s LAYOUT.bin SETPOINTS.bin COUNTS.bin SAMPLES.bin\n", argv[0]);
        return 2;
    }
    fl = fopen(argv[1], "rb");
    if (!fl) {
        fprintf(stderr, "%s: cannot open the layout %s\n", argv[0], argv[1]);
        return 2;
    }
    n_bytes = fread(layout, 1, sizeof layout, fl);
    fclose(fl);
    if (dhcvt_layout_load(layout, n_bytes, &config, reason, sizeof reason) != 0) {
        fprintf(stderr, "%s: %s\n", argv[1], reason);
        return 3;
    }
    fs = fopen(argv[2], "rb");
    fc = fopen(argv[3], "rb");
    fo = fopen(argv[4], "wb");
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
        dhcvt_target_step(&state, &config, &sp, counts[0], counts[1], counts[2], &out);
        fwrite(&out, sizeof out, 1, fo);
        ++n;
    }
    fclose(fs);
    fclose(fc);
    fclose(fo);
    return 0;
}
