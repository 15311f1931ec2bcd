/* sha256.c - SHA-256 and HMAC-SHA256 (see sha256.h). */
#include "sha256.h"

#ifdef __AVR__
#include <avr/pgmspace.h>
#define SHA256_K(i) pgm_read_dword(&sha256_k[i])
#else
#define PROGMEM
#define SHA256_K(i) (sha256_k[i])
#endif

/* First 32 bits of the fractional parts of the cube roots of the first 64
 * primes (FIPS 180-4, 4.2.2). In flash: 256 bytes the RAM cannot spare. */
static const uint32_t sha256_k[64] PROGMEM = {
    0x428a2f98UL, 0x71374491UL, 0xb5c0fbcfUL, 0xe9b5dba5UL, 0x3956c25bUL, 0x59f111f1UL, 0x923f82a4UL, 0xab1c5ed5UL,
    0xd807aa98UL, 0x12835b01UL, 0x243185beUL, 0x550c7dc3UL, 0x72be5d74UL, 0x80deb1feUL, 0x9bdc06a7UL, 0xc19bf174UL,
    0xe49b69c1UL, 0xefbe4786UL, 0x0fc19dc6UL, 0x240ca1ccUL, 0x2de92c6fUL, 0x4a7484aaUL, 0x5cb0a9dcUL, 0x76f988daUL,
    0x983e5152UL, 0xa831c66dUL, 0xb00327c8UL, 0xbf597fc7UL, 0xc6e00bf3UL, 0xd5a79147UL, 0x06ca6351UL, 0x14292967UL,
    0x27b70a85UL, 0x2e1b2138UL, 0x4d2c6dfcUL, 0x53380d13UL, 0x650a7354UL, 0x766a0abbUL, 0x81c2c92eUL, 0x92722c85UL,
    0xa2bfe8a1UL, 0xa81a664bUL, 0xc24b8b70UL, 0xc76c51a3UL, 0xd192e819UL, 0xd6990624UL, 0xf40e3585UL, 0x106aa070UL,
    0x19a4c116UL, 0x1e376c08UL, 0x2748774cUL, 0x34b0bcb5UL, 0x391c0cb3UL, 0x4ed8aa4aUL, 0x5b9cca4fUL, 0x682e6ff3UL,
    0x748f82eeUL, 0x78a5636fUL, 0x84c87814UL, 0x8cc70208UL, 0x90befffaUL, 0xa4506cebUL, 0xbef9a3f7UL, 0xc67178f2UL,
};

/* Rotate right. Not inlined, and by halves, bytes, then bits: a 32-bit shift by a constant is
 * ~10 AVR instructions per call site, and SHA-256 has 20 rotations a round; this one costs at
 * most 7 single-bit steps and exists once in flash. */
static uint32_t __attribute__((noinline)) sha256_rotr(uint32_t x, uint8_t n)
{
    if (n >= 16) {
        x = (x >> 16) | (x << 16);
        n -= 16;
    }
    if (n >= 8) {
        x = (x >> 8) | (x << 24);
        n -= 8;
    }
    while (n--)
        x = (x >> 1) | (x << 31);
    return x;
}

/* rotr(x, a) ^ rotr(x, b) ^ rotr(x, c), or ^ (x >> c) when shift: the four sigma functions of
 * FIPS 180-4 4.1.2 in one place. */
static uint32_t __attribute__((noinline)) sha256_sigma(uint32_t x, uint8_t a, uint8_t b, uint8_t c, uint8_t shift)
{
    uint32_t last = shift ? x >> c : sha256_rotr(x, c);
    return sha256_rotr(x, a) ^ sha256_rotr(x, b) ^ last;
}

/* One compression of the 64-byte block in s->block (FIPS 180-4, 6.2.2).
 * w holds the last 16 schedule words: w[t mod 16] is overwritten with
 * W[t] for t >= 16. */
static void sha256_compress(sha256_t *s)
{
    uint32_t w[16];
    uint32_t v[8];
    uint8_t t;
    for (t = 0; t < 16; t++) {
        const uint8_t *b = s->block + 4 * t;
        w[t] = ((uint32_t)b[0] << 24) | ((uint32_t)b[1] << 16) | ((uint32_t)b[2] << 8) | b[3];
    }
    for (t = 0; t < 8; t++)
        v[t] = s->h[t];
    for (t = 0; t < 64; t++) {
        uint32_t wt;
        if (t < 16) {
            wt = w[t];
        } else {
            uint32_t s0 = sha256_sigma(w[(t - 15) & 15], 7, 18, 3, 1);
            uint32_t s1 = sha256_sigma(w[(t - 2) & 15], 17, 19, 10, 1);
            wt = w[t & 15] + s0 + w[(t - 7) & 15] + s1;
            w[t & 15] = wt;
        }
        /* v = a b c d e f g h */
        uint32_t e = v[4];
        uint32_t ch = (e & v[5]) ^ (~e & v[6]);
        uint32_t t1 = v[7] + sha256_sigma(e, 6, 11, 25, 0) + ch + SHA256_K(t) + wt;
        uint32_t a = v[0];
        uint32_t maj = (a & v[1]) ^ (a & v[2]) ^ (v[1] & v[2]);
        uint32_t t2 = sha256_sigma(a, 2, 13, 22, 0) + maj;
        for (uint8_t i = 7; i > 0; i--)
            v[i] = v[i - 1];
        v[4] += t1;
        v[0] = t1 + t2;
    }
    for (t = 0; t < 8; t++)
        s->h[t] += v[t];
}

void sha256_init(sha256_t *s)
{
    /* FIPS 180-4, 5.3.3: fractional parts of the square roots of the first 8 primes. */
    s->h[0] = 0x6a09e667UL;
    s->h[1] = 0xbb67ae85UL;
    s->h[2] = 0x3c6ef372UL;
    s->h[3] = 0xa54ff53aUL;
    s->h[4] = 0x510e527fUL;
    s->h[5] = 0x9b05688cUL;
    s->h[6] = 0x1f83d9abUL;
    s->h[7] = 0x5be0cd19UL;
    s->used = 0;
    s->bytes = 0;
}

void sha256_update(sha256_t *s, const uint8_t *data, uint16_t len)
{
    while (len--) {
        s->block[s->used++] = *data++;
        s->bytes++;
        if (s->used == SHA256_BLOCK_LEN) {
            sha256_compress(s);
            s->used = 0;
        }
    }
}

static void sha256_put_be32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

void sha256_final(sha256_t *s, uint8_t digest[SHA256_DIGEST_LEN])
{
    uint8_t i;
    /* Padding: 0x80, zeros up to 56 mod 64, the length in bits, big-endian. */
    s->block[s->used++] = 0x80;
    if (s->used > 56) {
        while (s->used < SHA256_BLOCK_LEN)
            s->block[s->used++] = 0;
        sha256_compress(s);
        s->used = 0;
    }
    while (s->used < 56)
        s->block[s->used++] = 0;
    sha256_put_be32(s->block + 56, s->bytes >> 29);
    sha256_put_be32(s->block + 60, s->bytes << 3);
    sha256_compress(s);
    for (i = 0; i < 8; i++)
        sha256_put_be32(digest + 4 * i, s->h[i]);
}

/* The key padded to a block and XORed with pad (0x36 inner, 0x5c outer). */
static void hmac_start(sha256_t *s, const uint8_t *key, uint16_t key_len, uint8_t pad)
{
    uint8_t k[SHA256_BLOCK_LEN];
    uint8_t i;
    if (key_len > SHA256_BLOCK_LEN) {
        sha256_init(s);
        sha256_update(s, key, key_len);
        sha256_final(s, k);
        key_len = SHA256_DIGEST_LEN;
        key = k;
    }
    for (i = 0; i < SHA256_BLOCK_LEN; i++)
        k[i] = (uint8_t)((i < key_len ? key[i] : 0) ^ pad);
    sha256_init(s);
    sha256_update(s, k, SHA256_BLOCK_LEN);
}

void hmac_sha256(const uint8_t *key, uint16_t key_len, const uint8_t *msg, uint16_t msg_len,
                 uint8_t mac[SHA256_DIGEST_LEN])
{
    sha256_t s;
    uint8_t inner[SHA256_DIGEST_LEN];
    hmac_start(&s, key, key_len, 0x36);
    sha256_update(&s, msg, msg_len);
    sha256_final(&s, inner);
    hmac_start(&s, key, key_len, 0x5c);
    sha256_update(&s, inner, SHA256_DIGEST_LEN);
    sha256_final(&s, mac);
}
