/* HMAC-SHA256 authentication of protocol-v2 datagrams (see dhcvt_auth.h).
 *
 * HMAC (RFC 2104): H((K ^ opad) || H((K ^ ipad) || m)), with K the key padded to the 64-byte block
 * (a longer key is hashed first), ipad = 0x36, opad = 0x5c, H = SHA-256 (dhcvt_sha256 in
 * dhcvt_wire.c, FIPS 180-4). Tested against Python's hashlib/hmac on the FIPS 180-2 and RFC 4231
 * vectors (tests/test_remote_auth.py, through tool_auth_check.c). */
#include "dhcvt_auth.h"

#include <stdio.h>
#include <string.h>

#include "dhcvt_wire.h"

#define HMAC_MSG_MAX (65600 + DHCVT_TRAILER_BYTES + 1)

void dhcvt_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t n, uint8_t out[32]) {
    static uint8_t buf[64 + HMAC_MSG_MAX];
    uint8_t k[64], inner[32], outer[64 + 32];
    size_t i;
    memset(k, 0, sizeof k);
    if (key_len > 64) dhcvt_sha256(key, key_len, k);
    else memcpy(k, key, key_len);
    if (n > HMAC_MSG_MAX) n = HMAC_MSG_MAX; /* never reached: datagrams are at most 65535 bytes */
    for (i = 0; i < 64; ++i) buf[i] = (uint8_t)(k[i] ^ 0x36u);
    memcpy(buf + 64, msg, n);
    dhcvt_sha256(buf, 64 + n, inner);
    for (i = 0; i < 64; ++i) outer[i] = (uint8_t)(k[i] ^ 0x5cu);
    memcpy(outer + 64, inner, 32);
    dhcvt_sha256(outer, sizeof outer, out);
}

static void datagram_tag(const uint8_t *key, size_t key_len, uint8_t direction, const uint8_t *p, size_t n,
                         uint8_t out[32]) {
    static uint8_t msg[HMAC_MSG_MAX];
    if (n + 1 > sizeof msg) n = sizeof msg - 1;
    msg[0] = direction;
    memcpy(msg + 1, p, n);
    dhcvt_hmac_sha256(key, key_len, msg, n + 1, out);
}

size_t dhcvt_seal(const uint8_t *key, size_t key_len, uint8_t direction, uint64_t counter, uint8_t *p, size_t n) {
    put_be16(p + 6, (uint16_t)(get_be16(p + 6) | DHCVT_FLAG_AUTHENTICATED));
    put_be64(p + n, counter);
    datagram_tag(key, key_len, direction, p, n + 8, p + n + 8);
    return n + DHCVT_TRAILER_BYTES;
}

int dhcvt_open(const uint8_t *key, size_t key_len, uint8_t direction, uint8_t *p, size_t *n, uint64_t *counter) {
    uint8_t want[32], diff = 0;
    size_t body, i;
    if (*n < DHCVT_HEADER_BYTES + DHCVT_TRAILER_BYTES || !(get_be16(p + 6) & DHCVT_FLAG_AUTHENTICATED))
        return DHCVT_AUTH_UNAUTHENTICATED;
    body = *n - DHCVT_TAG_BYTES;
    datagram_tag(key, key_len, direction, p, body, want);
    for (i = 0; i < 32; ++i) diff |= (uint8_t)(want[i] ^ p[body + i]); /* constant time */
    if (diff) return DHCVT_AUTH_BAD_TAG;
    *counter = get_be64(p + body - 8);
    put_be16(p + 6, (uint16_t)(get_be16(p + 6) & ~DHCVT_FLAG_AUTHENTICATED));
    *n = body - 8;
    return DHCVT_AUTH_OK;
}

int dhcvt_replay_accept(dhcvt_replay_window *w, uint64_t counter) {
    uint64_t age;
    if (!w->any || counter > w->highest) {
        uint64_t shift = w->any ? counter - w->highest : 64;
        w->seen = shift < 64 ? (w->seen << shift) | 1u : 1u;
        w->highest = counter;
        w->any = 1;
        return 1;
    }
    age = w->highest - counter;
    if (age >= 64 || (w->seen >> age) & 1u) return 0;
    w->seen |= (uint64_t)1 << age;
    return 1;
}

static int hex_value(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int dhcvt_load_key(const char *path, uint8_t key[DHCVT_KEY_MAX_BYTES], size_t *key_len, char *err, size_t errlen) {
    FILE *f = fopen(path, "r");
    char line[512];
    size_t digits = 0;
    int hi = -1;
    if (f == NULL) {
        snprintf(err, errlen, "--key-file %s: cannot read the key file; expected a text file of hexadecimal digits",
                 path);
        return -1;
    }
    while (fgets(line, sizeof line, f) != NULL) {
        const char *c = line;
        while (*c == ' ' || *c == '\t') ++c;
        if (*c == '#') continue;
        for (; *c; ++c) {
            int v;
            if (*c == ' ' || *c == '\t' || *c == '\r' || *c == '\n') continue;
            v = hex_value((unsigned char)*c);
            if (v < 0 || digits / 2 >= DHCVT_KEY_MAX_BYTES) {
                fclose(f);
                snprintf(err, errlen, v < 0 ? "--key-file %s: expected hexadecimal digits only (whitespace and '#' "
                                              "comment lines ignored)"
                                            : "--key-file %s: key longer than 64 bytes (128 hexadecimal digits)",
                         path);
                return -1;
            }
            if (hi < 0) hi = v;
            else { key[digits / 2] = (uint8_t)(hi * 16 + v); hi = -1; }
            digits++;
        }
    }
    fclose(f);
    if (hi >= 0 || digits / 2 < DHCVT_KEY_MIN_BYTES) {
        snprintf(err, errlen, "--key-file %s: %lu hexadecimal digits; expected an even number, at least %d (%d bytes; "
                 "64 digits recommended)", path, (unsigned long)digits, 2 * DHCVT_KEY_MIN_BYTES, DHCVT_KEY_MIN_BYTES);
        return -1;
    }
    *key_len = digits / 2;
    return 0;
}
