/* Optional authentication of protocol-v2 datagrams: HMAC-SHA256 with a pre-shared key.
 *
 * The framing of acquisition/remote/PROTOCOL.md ("Authentication"), as acquisition.remote.auth:
 *   header (flags bit 15 set) | body | counter (uint64, big-endian) | tag (32 bytes)
 *   tag = HMAC-SHA256(key, direction || header | body | counter)    (RFC 2104, FIPS 180-4)
 * direction 'H' host -> target, 'T' target -> host. The counter is the sender's, per direction:
 * it starts at the sender's wall clock in microseconds and grows by one per datagram. The receiver
 * keeps a replay window (the highest counter and the 64 below it, RFC 4303 section 3.4.3).
 * Portable C99, no heap. */
#ifndef DHCVT_AUTH_H
#define DHCVT_AUTH_H

#include <stddef.h>
#include <stdint.h>

#define DHCVT_FLAG_AUTHENTICATED 0x8000u
#define DHCVT_TAG_BYTES 32
#define DHCVT_TRAILER_BYTES 40
#define DHCVT_KEY_MAX_BYTES 64
#define DHCVT_KEY_MIN_BYTES 16
#define DHCVT_DIR_HOST_TO_TARGET 'H'
#define DHCVT_DIR_TARGET_TO_HOST 'T'

enum { DHCVT_AUTH_OK = 0, DHCVT_AUTH_UNAUTHENTICATED = -1, DHCVT_AUTH_BAD_TAG = -2 };

typedef struct {
    uint64_t highest, seen; /* seen bit i: counter highest - i was accepted */
    int any;
} dhcvt_replay_window;

/* HMAC-SHA256 (RFC 2104) of msg[0..n) under key[0..key_len); n up to 65600 bytes. */
void dhcvt_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t n, uint8_t out[32]);

/* Seal p[0..n) in place (p needs n + DHCVT_TRAILER_BYTES bytes): flag, counter, tag; the new length. */
size_t dhcvt_seal(const uint8_t *key, size_t key_len, uint8_t direction, uint64_t counter, uint8_t *p, size_t n);

/* Verify p[0..*n) in place: on DHCVT_AUTH_OK the trailer is removed (*n shortened), the flag
 * cleared and *counter set; otherwise DHCVT_AUTH_UNAUTHENTICATED (no trailer) or DHCVT_AUTH_BAD_TAG. */
int dhcvt_open(const uint8_t *key, size_t key_len, uint8_t direction, uint8_t *p, size_t *n, uint64_t *counter);

/* 1 (and remembered) for a counter not seen before and within the window, else 0 (a replay). */
int dhcvt_replay_accept(dhcvt_replay_window *w, uint64_t counter);

/* Read a key file: hexadecimal digits, whitespace and '#' comment lines ignored, 16..64 bytes.
 * 0, or -1 with a message naming the file and what was expected. */
int dhcvt_load_key(const char *path, uint8_t key[DHCVT_KEY_MAX_BYTES], size_t *key_len, char *err, size_t errlen);

#endif
