/*
 * sha256.h - SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), for the
 * signed downlink (link_sign.c). Plain C99, written for an 8-bit CPU: no
 * heap, the 64 round constants in flash, a 16-word rolling message
 * schedule instead of the usual 64 words (64 bytes of stack, not 256).
 * avr-libc has no SHA-256, and the Nano cannot afford a big library.
 *
 * Measured (`make bench-sha`, simavr, 16 MHz, avr-gcc -Os): one 64-byte
 * block costs about SHA256_BLOCK_CYCLES cycles (see README.md); one
 * HMAC of a command frame is 4 blocks.
 */
#ifndef SHA256_H
#define SHA256_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SHA256_BLOCK_LEN 64
#define SHA256_DIGEST_LEN 32

typedef struct {
    uint32_t h[8];                   /* chaining state */
    uint8_t block[SHA256_BLOCK_LEN]; /* bytes of the block being filled */
    uint8_t used;                    /* bytes in block */
    uint32_t bytes;                  /* message length so far (messages here are < 4 GB) */
} sha256_t;

void sha256_init(sha256_t *s);
void sha256_update(sha256_t *s, const uint8_t *data, uint16_t len);
void sha256_final(sha256_t *s, uint8_t digest[SHA256_DIGEST_LEN]);

/* HMAC-SHA256 of msg under key (any length: a key longer than a block is
 * hashed first, as RFC 2104 says). */
void hmac_sha256(const uint8_t *key, uint16_t key_len, const uint8_t *msg, uint16_t msg_len,
                 uint8_t mac[SHA256_DIGEST_LEN]);

#ifdef __cplusplus
}
#endif

#endif /* SHA256_H */
