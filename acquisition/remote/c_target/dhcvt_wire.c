/* dhcvt protocol version 2: byte-level helpers and SHA-256 (see dhcvt_wire.h). */
#include "dhcvt_wire.h"

#include <string.h>

void put_be16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)(v >> 8); p[1] = (uint8_t)v; }
void put_be32(uint8_t *p, uint32_t v) { int i; for (i = 0; i < 4; ++i) p[i] = (uint8_t)(v >> (24 - 8 * i)); }
void put_be64(uint8_t *p, uint64_t v) { int i; for (i = 0; i < 8; ++i) p[i] = (uint8_t)(v >> (56 - 8 * i)); }
uint16_t get_be16(const uint8_t *p) { return (uint16_t)((p[0] << 8) | p[1]); }
uint32_t get_be32(const uint8_t *p) {
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | (uint32_t)p[3];
}
uint64_t get_be64(const uint8_t *p) { return ((uint64_t)get_be32(p) << 32) | get_be32(p + 4); }

/* IEEE-754 binary64 is assumed (C99 Annex F); only its byte order is handled here. */
static uint64_t f64_bits(double v) { uint64_t u; memcpy(&u, &v, 8); return u; }
static double bits_f64(uint64_t u) { double v; memcpy(&v, &u, 8); return v; }
void put_be_f64(uint8_t *p, double v) { put_be64(p, f64_bits(v)); }

void put_le(uint8_t *p, uint64_t v, int nbytes) { int i; for (i = 0; i < nbytes; ++i) p[i] = (uint8_t)(v >> (8 * i)); }
uint64_t get_le(const uint8_t *p, int nbytes) {
    uint64_t v = 0;
    int i;
    for (i = nbytes - 1; i >= 0; --i) v = (v << 8) | p[i];
    return v;
}
void put_le_f64(uint8_t *p, double v) { put_le(p, f64_bits(v), 8); }
double get_le_f64(const uint8_t *p) { return bits_f64(get_le(p, 8)); }

size_t put_header(uint8_t *p, uint8_t type, uint16_t flags, uint32_t session, uint32_t seq) {
    memcpy(p, "DHCV", 4);
    p[4] = DHCVT_PROTOCOL_VERSION;
    p[5] = type;
    put_be16(p + 6, flags);
    put_be32(p + 8, session);
    put_be32(p + 12, seq);
    return DHCVT_HEADER_BYTES;
}

int get_header(const uint8_t *p, size_t n, dhcvt_header *h) {
    if (n < DHCVT_HEADER_BYTES || memcmp(p, "DHCV", 4) != 0) return -1;
    h->version = p[4];
    h->type = p[5];
    h->flags = get_be16(p + 6);
    h->session = get_be32(p + 8);
    h->seq = get_be32(p + 12);
    return 0;
}

/* --- SHA-256, FIPS 180-4 section 6.2 ------------------------------------------------------- */
static const uint32_t K256[64] = {
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u};

#define ROTR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void sha256_block(uint32_t H[8], const uint8_t *blk) {
    uint32_t W[64], a, b, c, d, e, f, g, h, t1, t2;
    int t;
    for (t = 0; t < 16; ++t) W[t] = get_be32(blk + 4 * t);
    for (t = 16; t < 64; ++t) {
        uint32_t s0 = ROTR(W[t - 15], 7) ^ ROTR(W[t - 15], 18) ^ (W[t - 15] >> 3);
        uint32_t s1 = ROTR(W[t - 2], 17) ^ ROTR(W[t - 2], 19) ^ (W[t - 2] >> 10);
        W[t] = W[t - 16] + s0 + W[t - 7] + s1;
    }
    a = H[0]; b = H[1]; c = H[2]; d = H[3]; e = H[4]; f = H[5]; g = H[6]; h = H[7];
    for (t = 0; t < 64; ++t) {
        t1 = h + (ROTR(e, 6) ^ ROTR(e, 11) ^ ROTR(e, 25)) + ((e & f) ^ (~e & g)) + K256[t] + W[t];
        t2 = (ROTR(a, 2) ^ ROTR(a, 13) ^ ROTR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        h = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    H[0] += a; H[1] += b; H[2] += c; H[3] += d; H[4] += e; H[5] += f; H[6] += g; H[7] += h;
}

void dhcvt_sha256(const uint8_t *data, size_t n, uint8_t out[32]) {
    uint32_t H[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                     0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
    uint8_t tail[128];
    size_t full = n / 64, rest = n % 64, i, tail_len;
    for (i = 0; i < full; ++i) sha256_block(H, data + 64 * i);
    memset(tail, 0, sizeof tail);
    memcpy(tail, data + 64 * full, rest);
    tail[rest] = 0x80;
    tail_len = rest + 1 + 8 <= 64 ? 64 : 128;
    put_be64(tail + tail_len - 8, (uint64_t)n * 8u);
    sha256_block(H, tail);
    if (tail_len == 128) sha256_block(H, tail + 64);
    for (i = 0; i < 8; ++i) put_be32(out + 4 * i, H[i]);
}
