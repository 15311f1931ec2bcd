/* nanolink: the framing of the Nano <-> ground station link (see protocol/SPEC.md).
 *
 * Frame: STX 0xA5 | LEN | VER | SEQ | MSGID | payload (LEN bytes) | CRC16 little-endian
 * CRC-16/CCITT-FALSE over LEN..payload, then over the message's crc_extra byte.
 *
 * C99, no heap, no stdio: the same code runs on the ATmega328P and in the host tests.
 * The decoder holds one candidate frame and is fed one byte at a time, typically from the main
 * loop draining the UART receive ring buffer (not from the ISR: a rejected candidate rescans the
 * bytes it held). Its buffer is NL_RX_BUFFER bytes, the longest frame of this version (52 bytes,
 * a signed SET_KEY, not NL_MAX_FRAME): a candidate is rejected by its header unless it is a known
 * message, so no candidate is ever held longer. sizeof(nl_decoder_t) is 73 bytes on AVR.
 */
#ifndef NANOLINK_H
#define NANOLINK_H

#include <stdint.h>

#include "nl_messages.h"

#ifdef __cplusplus
extern "C" {
#endif

#define NL_CRC_INIT 0xFFFFu

/* One CRC-16/CCITT-FALSE step (poly 0x1021, no reflection). Bitwise, no table: 512 bytes of
   flash matter more on the Nano than the ~100 cycles a byte costs at 5760 bytes/s. */
uint16_t nl_crc16_update(uint16_t crc, uint8_t byte);
/* CRC of len bytes, starting from NL_CRC_INIT. */
uint16_t nl_crc16(const uint8_t *data, uint8_t len);

/* Little-endian field access, used by the generated pack/unpack functions. */
void nl_put_u16(uint8_t *p, uint16_t v);
void nl_put_u32(uint8_t *p, uint32_t v);
uint16_t nl_get_u16(const uint8_t *p);
uint32_t nl_get_u32(const uint8_t *p);

/* Write STX, LEN, VER, SEQ, MSGID before the payload already at frame + NL_HEADER_LEN, and the
   CRC after it; returns the frame length (len + NL_OVERHEAD). */
uint8_t nl_finish_frame(uint8_t *frame, uint8_t seq, uint8_t msgid, uint8_t len, uint8_t crc_extra);

/* A valid frame, as handed to the frame handler. payload points into the decoder's buffer and is
   valid only during the call; unpack it with nl_unpack_<name>(f->payload, &msg). */
typedef struct {
    uint8_t msgid;
    uint8_t seq;
    uint8_t len;
    const uint8_t *payload;
    const uint8_t *frame; /* the whole frame from its STX (what a signature covers), same lifetime */
} nl_frame_t;

/* The signature block of a signed downlink frame (link_id, timestamp, mac: SPEC.md 11), or NULL
   when the frame carries none. The mac covers frame[1] up to the mac itself: LEN VER SEQ MSGID,
   the fields, link_id and timestamp (signature + NL_SIGN_LINK_ID_LEN + NL_SIGN_STAMP_LEN - frame - 1
   bytes). */
const uint8_t *nl_frame_signature(const nl_frame_t *f);

/* Called once per valid, non-duplicate frame (duplicates too with keep_duplicates). It must not
   feed the same decoder. */
typedef void (*nl_frame_handler_t)(void *ctx, const nl_frame_t *frame);

/* Counters are since nl_decoder_init and wrap at 65535. Each rejected candidate (a byte 0xA5 that
   did not start a valid frame) increments exactly one of crc_errors, bad_length, unknown_msgid,
   version_mismatch. See SPEC.md "Receiver behaviour" for the exact rules. */
typedef struct {
    uint8_t buf[NL_RX_BUFFER]; /* the candidate frame, buf[0] == NL_STX when n > 0 */
    uint8_t n;                 /* bytes in buf */
    uint8_t have_last;         /* a frame was accepted: last_seq/last_crc are meaningful */
    uint8_t last_seq;
    uint16_t last_crc;         /* with last_seq: recognises a duplicated frame */
    uint8_t keep_duplicates;   /* set after nl_decoder_init: a duplicate is counted and delivered too
                                  (the Nano's downlink: a copy of the last command is a replay, which
                                  the signature check refuses and counts under its own counter) */
    uint16_t frames_ok;        /* valid frames delivered */
    uint16_t crc_errors;       /* complete candidates whose CRC is wrong */
    uint16_t bad_length;       /* LEN > NL_MAX_PAYLOAD, or LEN != the length of MSGID */
    uint16_t unknown_msgid;    /* MSGID is not a message of this version */
    uint16_t version_mismatch; /* VER != NL_PROTOCOL_VERSION (another version, or noise) */
    uint16_t lost;             /* frames missing according to SEQ gaps */
    uint16_t duplicates;       /* valid frames equal to the previous one (same SEQ and CRC), dropped
                                  (delivered with keep_duplicates) */
    uint16_t garbage_bytes;    /* bytes discarded outside valid frames */
} nl_decoder_t;

void nl_decoder_init(nl_decoder_t *d);
void nl_decoder_feed(nl_decoder_t *d, uint8_t byte, nl_frame_handler_t on_frame, void *ctx);

/* Sum of the rejection counters (what HEALTH.rx_rejected reports). */
uint16_t nl_decoder_rejected(const nl_decoder_t *d);

#ifdef __cplusplus
}
#endif

#endif /* NANOLINK_H */
