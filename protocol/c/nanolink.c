/* nanolink framing: CRC, frame assembly and the byte-at-a-time decoder. See nanolink.h. */
#include "nanolink.h"

#define NL_REJECT 0xFFu /* nl_check result; never a frame length (those are <= NL_MAX_FRAME) */

uint16_t nl_crc16_update(uint16_t crc, uint8_t byte)
{
    uint8_t i;
    crc ^= (uint16_t)byte << 8;
    for (i = 0; i < 8; i++)
        crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    return crc;
}

uint16_t nl_crc16(const uint8_t *data, uint8_t len)
{
    uint16_t crc = NL_CRC_INIT;
    while (len--)
        crc = nl_crc16_update(crc, *data++);
    return crc;
}

void nl_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

void nl_put_u32(uint8_t *p, uint32_t v)
{
    nl_put_u16(p, (uint16_t)v);
    nl_put_u16(p + 2, (uint16_t)(v >> 16));
}

uint16_t nl_get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

uint32_t nl_get_u32(const uint8_t *p)
{
    return nl_get_u16(p) | ((uint32_t)nl_get_u16(p + 2) << 16);
}

uint8_t nl_finish_frame(uint8_t *frame, uint8_t seq, uint8_t msgid, uint8_t len, uint8_t crc_extra)
{
    uint16_t crc;
    frame[0] = NL_STX;
    frame[1] = len;
    frame[2] = NL_PROTOCOL_VERSION;
    frame[3] = seq;
    frame[4] = msgid;
    crc = nl_crc16_update(nl_crc16(frame + 1, (uint8_t)(len + NL_HEADER_LEN - 1)), crc_extra);
    nl_put_u16(frame + NL_HEADER_LEN + len, crc);
    return (uint8_t)(len + NL_OVERHEAD);
}

void nl_decoder_init(nl_decoder_t *d)
{
    uint8_t *p = (uint8_t *)d;
    uint16_t i;
    for (i = 0; i < sizeof(*d); i++)
        p[i] = 0;
}

uint16_t nl_decoder_rejected(const nl_decoder_t *d)
{
    return (uint16_t)(d->crc_errors + d->bad_length + d->unknown_msgid + d->version_mismatch);
}

/* Judge the candidate in buf (buf[0] == STX). Returns 0 when more bytes are needed, NL_REJECT
   when it is not a valid frame (one counter incremented), else the frame length. Each decision
   depends only on the first bytes of the candidate, never on how many bytes follow, so feeding
   byte by byte or in chunks gives the same result. A candidate is decided within
   NL_LONGEST_PAYLOAD + NL_OVERHEAD bytes of its STX, which bounds how long it can hold back the
   frames after it. */
static uint8_t nl_check(nl_decoder_t *d)
{
    const uint8_t *b = d->buf;
    uint8_t n = d->n;
    uint8_t len, frame_len, expected_len, extra;
    uint16_t crc, received;

    if (n < 2)
        return 0;
    len = b[1];
    if (len > NL_MAX_PAYLOAD) {
        d->bad_length++;
        return NL_REJECT;
    }
    frame_len = (uint8_t)(len + NL_OVERHEAD);
    if (n < 3)
        return 0;
    if (b[2] != NL_PROTOCOL_VERSION) {
        /* Rejected at once rather than after LEN + 7 bytes: waiting would delay the frames
           behind a stray 0xA5 by up to 64 bytes, and a frame of another version is useless. */
        d->version_mismatch++;
        return NL_REJECT;
    }
    if (n < NL_HEADER_LEN)
        return 0;
    if (!nl_message_info(b[4], &expected_len, &extra)) {
        d->unknown_msgid++;
        return NL_REJECT;
    }
    /* A downlink message may carry a signature block (SPEC.md 11); whether it must is the
       command layer's decision (the Nano refuses unsigned commands and counts them). */
    if (len != expected_len && !(len == expected_len + NL_SIGNATURE_LEN && nl_message_is_downlink(b[4]))) {
        d->bad_length++;
        return NL_REJECT;
    }
    if (n < frame_len)
        return 0;
    crc = nl_crc16_update(nl_crc16(b + 1, (uint8_t)(len + NL_HEADER_LEN - 1)), extra);
    received = nl_get_u16(b + NL_HEADER_LEN + len);
    if (crc != received) {
        d->crc_errors++;
        return NL_REJECT;
    }
    return frame_len;
}

static void nl_deliver(nl_decoder_t *d, uint8_t frame_len, nl_frame_handler_t on_frame, void *ctx)
{
    nl_frame_t f;
    uint16_t crc = nl_get_u16(d->buf + frame_len - NL_CRC_LEN);
    f.seq = d->buf[3];
    f.msgid = d->buf[4];
    f.len = d->buf[1];
    f.payload = d->buf + NL_HEADER_LEN;
    f.frame = d->buf;
    if (d->have_last && f.seq == d->last_seq && crc == d->last_crc) {
        d->duplicates++; /* the XBee or a retrying radio repeated the frame, or a stranger did */
        if (!d->keep_duplicates)
            return;
    } else if (d->have_last && f.msgid != NL_MSG_BOOT) {
        /* A BOOT follows a reset of the sender, whose numbering restarts: not a loss. */
        d->lost = (uint16_t)(d->lost + (uint8_t)(f.seq - d->last_seq - 1u));
    }
    d->have_last = 1;
    d->last_seq = f.seq;
    d->last_crc = crc;
    d->frames_ok++;
    if (on_frame)
        on_frame(ctx, &f);
}

/* Drop the first `drop` bytes, then everything up to the next STX. Rejected candidates drop
   just their STX, so the bytes after it are searched again: a corrupted frame never hides the
   frame that follows it. */
static void nl_discard(nl_decoder_t *d, uint8_t drop, uint8_t count_dropped)
{
    uint8_t from = drop, to = 0;
    if (count_dropped)
        d->garbage_bytes = (uint16_t)(d->garbage_bytes + drop);
    while (from < d->n && d->buf[from] != NL_STX) {
        from++;
        d->garbage_bytes++;
    }
    while (from < d->n)
        d->buf[to++] = d->buf[from++];
    d->n = to;
}

void nl_decoder_feed(nl_decoder_t *d, uint8_t byte, nl_frame_handler_t on_frame, void *ctx)
{
    uint8_t r;
    if (d->n == 0 && byte != NL_STX) {
        d->garbage_bytes++;
        return;
    }
    if (d->n >= sizeof(d->buf)) /* cannot happen: nl_check decides within NL_RX_BUFFER bytes */
        nl_discard(d, 1, 1);
    d->buf[d->n++] = byte;
    while (d->n) {
        r = nl_check(d);
        if (r == 0)
            return;
        if (r == NL_REJECT) {
            nl_discard(d, 1, 1);
        } else {
            nl_deliver(d, r, on_frame, ctx);
            nl_discard(d, r, 0);
        }
    }
}

const uint8_t *nl_frame_signature(const nl_frame_t *f)
{
    uint8_t len, extra;
    if (!nl_message_is_downlink(f->msgid) || !nl_message_info(f->msgid, &len, &extra))
        return 0;
    if (f->len != (uint8_t)(len + NL_SIGNATURE_LEN))
        return 0;
    return f->payload + len;
}
