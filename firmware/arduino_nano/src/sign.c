/* sign.c - signed downlink: key, high-water mark, frame check (see sign.h). */
#include "sign.h"

#include "nv.h"
#include "sha256.h"

/* ---- 48-bit little-endian timestamps ------------------------------------ */

/* <0, 0, >0 as a < b, a == b, a > b. */
static int8_t sign_stamp_cmp(const uint8_t *a, const uint8_t *b)
{
    for (int8_t i = NL_SIGN_STAMP_LEN - 1; i >= 0; i--)
        if (a[i] != b[i])
            return a[i] < b[i] ? -1 : 1;
    return 0;
}

static void sign_stamp_copy(uint8_t *dst, const uint8_t *src)
{
    for (uint8_t i = 0; i < NL_SIGN_STAMP_LEN; i++)
        dst[i] = src[i];
}

/* dst = src + add, saturating at 2^48 - 1 (a mark past the end refuses everything after: the
 * ground station's clock would have to run 89 years). */
static void sign_stamp_add(uint8_t *dst, const uint8_t *src, uint32_t add)
{
    uint8_t term[NL_SIGN_STAMP_LEN] = {0, 0, 0, 0, 0, 0};
    uint16_t carry = 0;
    nl_put_u32(term, add);
    for (uint8_t i = 0; i < NL_SIGN_STAMP_LEN; i++) {
        carry = (uint16_t)(carry + src[i] + term[i]);
        dst[i] = (uint8_t)carry;
        carry >>= 8;
    }
    if (carry)
        for (uint8_t i = 0; i < NL_SIGN_STAMP_LEN; i++)
            dst[i] = 0xFF;
}

/* ---- EEPROM ------------------------------------------------------------- */

static uint8_t sign_mark_read(uint8_t slot, uint8_t *stamp)
{
    uint8_t b[SIGN_MARK_SLOT];
    nv_read_block((uint16_t)(SIGN_MARK_ADDR + slot * SIGN_MARK_SLOT), b, SIGN_MARK_SLOT);
    if (nl_get_u16(b + NL_SIGN_STAMP_LEN) != nl_crc16(b, NL_SIGN_STAMP_LEN))
        return 0;
    sign_stamp_copy(stamp, b);
    return 1;
}

static uint8_t sign_mark_write(uint8_t slot, const uint8_t *stamp)
{
    uint8_t b[SIGN_MARK_SLOT];
    sign_stamp_copy(b, stamp);
    nl_put_u16(b + NL_SIGN_STAMP_LEN, nl_crc16(b, NL_SIGN_STAMP_LEN));
    return nv_write_block((uint16_t)(SIGN_MARK_ADDR + slot * SIGN_MARK_SLOT), b, SIGN_MARK_SLOT);
}

static void sign_load(sign_t *s)
{
    uint8_t b[SIGN_KEY_RECORD];
    nv_read_block(SIGN_KEY_ADDR, b, SIGN_KEY_RECORD);
    s->has_key = b[0] == SIGN_KEY_VERSION && nl_get_u16(b + 1 + NL_KEY_BYTES) == nl_crc16(b, 1 + NL_KEY_BYTES);
    for (uint8_t i = 0; i < NL_KEY_BYTES; i++)
        s->key[i] = s->has_key ? b[1 + i] : 0;

    uint8_t a[NL_SIGN_STAMP_LEN], c[NL_SIGN_STAMP_LEN];
    uint8_t ok_a = sign_mark_read(0, a), ok_c = sign_mark_read(1, c);
    for (uint8_t i = 0; i < NL_SIGN_STAMP_LEN; i++)
        s->mark[i] = 0;
    s->mark_slot = 0;
    if (ok_a)
        sign_stamp_copy(s->mark, a);
    if (ok_c && (!ok_a || sign_stamp_cmp(c, a) > 0)) {
        sign_stamp_copy(s->mark, c);
        s->mark_slot = 1;
    }
}

void sign_init(sign_t *s, uint32_t now_ms, uint8_t pair_jumper)
{
    sign_load(s);
    sign_stamp_copy(s->newest, s->mark);
    for (uint8_t i = 0; i < SIGN_STREAMS; i++)
        s->streams[i].used = 0;
    s->next_stream = 0;
    s->pairing = pair_jumper ? 1 : 0;
    s->pairing_until_ms = now_ms + SIGN_PAIRING_WINDOW_MS;
    s->unsigned_frames = 0;
    s->bad_signature = 0;
    s->replayed = 0;
    s->old = 0;
    s->throttled = 0;
    s->last_refusal_ms = now_ms - NL_SIGN_CHECK_GAP_MS;
}

uint8_t sign_set_key(sign_t *s, const uint8_t key[NL_KEY_BYTES])
{
    uint8_t b[SIGN_KEY_RECORD];
    b[0] = SIGN_KEY_VERSION;
    for (uint8_t i = 0; i < NL_KEY_BYTES; i++)
        b[1 + i] = key[i];
    nl_put_u16(b + 1 + NL_KEY_BYTES, nl_crc16(b, 1 + NL_KEY_BYTES));
    uint8_t ok = nv_write_block(SIGN_KEY_ADDR, b, SIGN_KEY_RECORD);
    /* A new key starts a new timestamp space: frames signed with the old key fail the mac. */
    uint8_t zero[NL_SIGN_STAMP_LEN] = {0, 0, 0, 0, 0, 0};
    ok &= sign_mark_write(0, zero) & sign_mark_write(1, zero);
    sign_load(s); /* the write read back right, so this is the new key */
    sign_stamp_copy(s->newest, s->mark);
    for (uint8_t i = 0; i < SIGN_STREAMS; i++)
        s->streams[i].used = 0;
    s->next_stream = 0;
    if (ok)
        s->pairing = 0;
    return ok;
}

uint8_t sign_pairing_open(sign_t *s, uint32_t now_ms)
{
    if (s->pairing && (int32_t)(now_ms - s->pairing_until_ms) >= 0)
        s->pairing = 0;
    return s->pairing;
}

uint8_t sign_key_state(sign_t *s, uint32_t now_ms)
{
    if (sign_pairing_open(s, now_ms))
        return NL_KEY_STATE_PAIRING;
    return s->has_key ? NL_KEY_STATE_SET : NL_KEY_STATE_NONE;
}

uint32_t sign_floor_lo(const sign_t *s)
{
    return nl_get_u32(s->newest);
}

uint16_t sign_floor_hi(const sign_t *s)
{
    return nl_get_u16(s->newest + 4);
}

/* ---- the check ---------------------------------------------------------- */

static sign_stream_t *sign_stream(sign_t *s, uint8_t link_id)
{
    for (uint8_t i = 0; i < SIGN_STREAMS; i++)
        if (s->streams[i].used && s->streams[i].link_id == link_id)
            return &s->streams[i];
    return 0;
}

/* A slot for a new link: the slots in turn, the oldest-taken one is reused when all are. Forgetting
 * a link is safe: a link not in the table must sign above `newest`, which is above all it ever
 * sent. */
static sign_stream_t *sign_stream_new(sign_t *s, uint8_t link_id)
{
    sign_stream_t *pick = &s->streams[s->next_stream];
    s->next_stream = (uint8_t)((s->next_stream + 1) % SIGN_STREAMS);
    pick->used = 1;
    pick->link_id = link_id;
    return pick;
}

sign_result_t sign_check(sign_t *s, const nl_frame_t *f, uint32_t now_ms)
{
    const uint8_t *sig = nl_frame_signature(f);
    if (!sig) {
        s->unsigned_frames++;
        return SIGN_UNSIGNED;
    }
    /* Only a refused check closes the gate for NL_SIGN_CHECK_GAP_MS: the ground station's own
     * commands follow each other freely, a stranger's frames (bad macs, replays) cost at most
     * one 24 ms check per gap. Set now, put back when the frame is accepted. */
    uint32_t refused_before = s->last_refusal_ms;
    if ((uint32_t)(now_ms - refused_before) < NL_SIGN_CHECK_GAP_MS) {
        s->throttled++;
        return SIGN_THROTTLED;
    }
    s->last_refusal_ms = now_ms;
    const uint8_t link_id = sig[0];
    const uint8_t *stamp = sig + NL_SIGN_LINK_ID_LEN;
    const uint8_t *mac = stamp + NL_SIGN_STAMP_LEN;

    /* The mac first: an unauthenticated timestamp must not tell a stranger anything, nor move
     * any state. 4 SHA-256 blocks, 390 000 cycles (README: figures). */
    uint8_t digest[SHA256_DIGEST_LEN];
    uint8_t diff = (uint8_t)!s->has_key;
    hmac_sha256(s->key, NL_KEY_BYTES, f->frame + 1, (uint16_t)(mac - (f->frame + 1)), digest);
    for (uint8_t i = 0; i < NL_SIGN_MAC_LEN; i++)
        diff |= (uint8_t)(digest[i] ^ mac[i]); /* constant time: no early exit on the first difference */
    if (diff) {
        s->bad_signature++;
        return SIGN_BAD_SIGNATURE;
    }

    sign_stream_t *t = sign_stream(s, link_id);
    const uint8_t *floor = t ? t->last : s->newest;
    int8_t c = sign_stamp_cmp(stamp, floor);
    if (c <= 0) {
        if (c == 0 && t)
            s->replayed++;
        else
            s->old++;
        return c == 0 && t ? SIGN_REPLAYED : SIGN_OLD;
    }
    /* For a known link, its stamp may still be at or under `newest` (another link is ahead):
     * fine, links have their own clocks. The mark must cover every accepted stamp. */
    if (sign_stamp_cmp(stamp, s->mark) > 0) {
        uint8_t mark[NL_SIGN_STAMP_LEN];
        uint8_t slot = (uint8_t)(s->mark_slot ^ 1);
        sign_stamp_add(mark, stamp, SIGN_RESERVE_TICKS);
        if (!sign_mark_write(slot, mark))
            return SIGN_STORAGE;
        sign_stamp_copy(s->mark, mark);
        s->mark_slot = slot;
    }
    if (!t)
        t = sign_stream_new(s, link_id);
    sign_stamp_copy(t->last, stamp);
    if (sign_stamp_cmp(stamp, s->newest) > 0)
        sign_stamp_copy(s->newest, stamp);
    s->last_refusal_ms = refused_before;
    return SIGN_OK;
}

