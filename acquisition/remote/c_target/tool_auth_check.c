/* Check tool for the target's SHA-256 and HMAC-SHA256 (the tests compare it with hashlib/hmac).
 *
 *   tool_auth_check sha256 MESSAGE_FILE          prints SHA-256(message) in hex
 *   tool_auth_check hmac KEY_HEX MESSAGE_FILE    prints HMAC-SHA256(key, message) in hex
 *
 * Build: cc -std=c99 -O2 tool_auth_check.c dhcvt_auth.c dhcvt_wire.c -o tool_auth_check */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dhcvt_auth.h"
#include "dhcvt_wire.h"

static unsigned char *read_all(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    unsigned char *data;
    long size;
    if (f == NULL || fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) return NULL;
    data = (unsigned char *)malloc((size_t)size + 1);
    if (data == NULL || fread(data, 1, (size_t)size, f) != (size_t)size) return NULL;
    fclose(f);
    *n = (size_t)size;
    return data;
}

int main(int argc, char **argv) {
    uint8_t out[32], key[256];
    size_t n = 0, key_len = 0, i;
    unsigned char *msg;
    if (argc == 3 && !strcmp(argv[1], "sha256")) {
        if ((msg = read_all(argv[2], &n)) == NULL) return 1;
        dhcvt_sha256(msg, n, out);
    } else if (argc == 4 && !strcmp(argv[1], "hmac")) {
        for (i = 0; argv[2][2 * i] && argv[2][2 * i + 1] && i < sizeof key; ++i) {
            unsigned v;
            if (sscanf(argv[2] + 2 * i, "%2x", &v) != 1) return 2;
            key[i] = (uint8_t)v;
        }
        key_len = i;
        if ((msg = read_all(argv[3], &n)) == NULL) return 1;
        dhcvt_hmac_sha256(key, key_len, msg, n, out);
    } else {
        fprintf(stderr, "usage: tool_auth_check sha256 FILE | hmac KEY_HEX FILE\n");
        return 2;
    }
    for (i = 0; i < 32; ++i) printf("%02x", out[i]);
    printf("\n");
    free(msg);
    return 0;
}
