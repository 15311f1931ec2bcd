/*
 * sign.h - the signed downlink (protocol/SPEC.md section 11): the link key
 * and the timestamp high-water mark in EEPROM, the check of every command
 * frame, the pairing window. Plain C over nv.h, host-tested.
 *
 * EEPROM layout (after the settings, bytes 0..13):
 *   SIGN_KEY_ADDR   (35 bytes): SIGN_KEY_VERSION, the 32 key bytes, CRC-16
 *                   of those 33 bytes (little-endian). Wrong version or CRC
 *                   (blank chip): no key, every command is refused.
 *   SIGN_MARK_ADDR  (2 slots of 8 bytes): a 48-bit timestamp (little-endian)
 *                   and the CRC-16 of its 6 bytes. The larger valid slot is
 *                   the high-water mark; writes go to the other slot, so a
 *                   write torn by a power cut leaves the previous mark.
 *
 * The mark: every accepted timestamp is <= the mark in EEPROM. Before a
 * timestamp above it is accepted, timestamp + SIGN_RESERVE_TICKS is written
 * (at most one EEPROM write per NL_SIGN_RESERVE_S of ground-station time).
 * At boot the newest accepted timestamp starts at the mark, so nothing
 * recorded before a reset can be replayed after it.
 */
#ifndef SIGN_H
#define SIGN_H

#include <stdint.h>

#include "config.h"
#include "nanolink.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SIGN_KEY_VERSION 1
#define SIGN_KEY_ADDR 16
#define SIGN_KEY_RECORD (1 + NL_KEY_BYTES + 2)
#define SIGN_MARK_ADDR (SIGN_KEY_ADDR + SIGN_KEY_RECORD + 1)
#define SIGN_MARK_SLOT 8
#define SIGN_STAMP_TICKS_PER_S 100000UL /* 10 us units */
#define SIGN_RESERVE_TICKS ((uint32_t)NL_SIGN_RESERVE_S * SIGN_STAMP_TICKS_PER_S)

/* Outcome of sign_check(), one counter each in HEALTH. */
typedef enum {
    SIGN_OK = 0,
    SIGN_UNSIGNED,      /* no signature block */
    SIGN_BAD_SIGNATURE, /* wrong mac, or no key on the Nano */
    SIGN_REPLAYED,      /* the timestamp of the last accepted frame of that link again */
    SIGN_OLD,           /* an older timestamp */
    SIGN_THROTTLED,     /* not checked: less than NL_SIGN_CHECK_GAP_MS after the last refusal */
    SIGN_STORAGE        /* the new high-water mark could not be written */
} sign_result_t;

typedef struct {
    uint8_t link_id;
    uint8_t used;
    uint8_t last[NL_SIGN_STAMP_LEN]; /* newest accepted timestamp of this link */
} sign_stream_t;

typedef struct {
    uint8_t key[NL_KEY_BYTES];
    uint8_t has_key;
    uint8_t newest[NL_SIGN_STAMP_LEN]; /* max(newest accepted, mark read at boot) */
    uint8_t mark[NL_SIGN_STAMP_LEN];   /* high-water mark in EEPROM */
    uint8_t mark_slot;                 /* slot holding the mark (the next write goes to the other) */
    uint8_t pairing;                   /* pairing window open (jumper at boot) */
    uint32_t pairing_until_ms;
    sign_stream_t streams[SIGN_STREAMS];
    uint8_t next_stream;               /* slot the next new link takes */
    uint16_t unsigned_frames;
    uint16_t bad_signature;
    uint16_t replayed;
    uint16_t old;
    uint16_t throttled;
    uint32_t last_refusal_ms;          /* when the last signed frame was refused */
} sign_t;

/* Load key and mark from EEPROM; pair_jumper: the PAIR jumper was in at
 * boot, which opens the pairing window for SIGN_PAIRING_WINDOW_MS. */
void sign_init(sign_t *s, uint32_t now_ms, uint8_t pair_jumper);

/* Check a downlink command frame (delivered by the decoder, so its CRC and
 * length are right) at now_ms. SIGN_OK: carry it out. Anything else: refuse
 * it silently (the counter is already incremented). One mac check costs
 * ~24 ms of CPU (README): after a refused one, no other is made for
 * NL_SIGN_CHECK_GAP_MS, so a stranger's flood of signed-looking or replayed
 * frames takes at most a quarter of the loop from the LIDAR (it can still
 * delay real commands: the ground station retries). */
sign_result_t sign_check(sign_t *s, const nl_frame_t *f, uint32_t now_ms);

/* 1 while SET_KEY may be carried out. */
uint8_t sign_pairing_open(sign_t *s, uint32_t now_ms);

/* Store a new key (and a zero mark); closes the pairing window. Returns 1
 * when the EEPROM read back right. */
uint8_t sign_set_key(sign_t *s, const uint8_t key[NL_KEY_BYTES]);

/* NL_KEY_STATE_* now. */
uint8_t sign_key_state(sign_t *s, uint32_t now_ms);

/* The 48-bit floor a new link must sign above (HEALTH.stamp_floor_*). */
uint32_t sign_floor_lo(const sign_t *s);
uint16_t sign_floor_hi(const sign_t *s);

#ifdef __cplusplus
}
#endif

#endif /* SIGN_H */
