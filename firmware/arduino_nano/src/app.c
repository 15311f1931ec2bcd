/* app.c - main-loop logic of the trigger unit (see app.h). */
#include "app.h"

#include "config.h"
#include "nanolink.h"
#include "uart.h"

/* Bytes of downlink fed to the decoder per pass: more than arrive in a
 * pass at 57600 baud (5.8 bytes/ms), so the 64-byte RX ring never fills. */
#define APP_RX_PER_PASS 32

static void app_trig_config(const settings_t *s, trig_config_t *c)
{
    for (uint8_t i = 0; i < 3; i++)
        c->threshold_cm[i] = s->threshold_cm[i];
    c->hysteresis_cm = s->hysteresis_cm;
}

static uint16_t app_clamp_cm(uint16_t cm)
{
    return cm > NL_DISTANCE_DISTANCE_CM_MAX ? NL_DISTANCE_DISTANCE_CM_MAX : cm;
}

/* ---- uplink frames ------------------------------------------------------ */

static void app_send_mode(app_t *a, uint32_t now_ms, uint8_t reason)
{
    uint8_t f[NL_MAX_FRAME];
    nl_mode_t m = {now_ms, a->mode.mode, reason};
    link_queue(&a->link, f, nl_pack_mode(f, link_next_seq(&a->link), &m));
}

static void app_send_config(app_t *a, uint32_t now_ms)
{
    uint8_t f[NL_MAX_FRAME];
    nl_config_t c;
    c.time_ms = now_ms;
    c.threshold1_cm = a->cfg.threshold_cm[0];
    c.threshold2_cm = a->cfg.threshold_cm[1];
    c.threshold3_cm = a->cfg.threshold_cm[2];
    c.hysteresis_cm = a->cfg.hysteresis_cm;
    c.safety_cm = a->cfg.safety_cm;
    c.distance_rate_hz = a->cfg.distance_rate_hz;
    link_queue(&a->link, f, nl_pack_config(f, link_next_seq(&a->link), &c));
}

static void app_send_ack(app_t *a, uint32_t now_ms, const nl_frame_t *cmd)
{
    uint8_t f[NL_MAX_FRAME];
    nl_ack_t m = {now_ms, cmd->msgid, cmd->seq};
    link_queue(&a->link, f, nl_pack_ack(f, link_next_seq(&a->link), &m));
}

static void app_send_nack(app_t *a, uint32_t now_ms, const nl_frame_t *cmd, uint8_t reason)
{
    uint8_t f[NL_MAX_FRAME];
    nl_nack_t m = {now_ms, cmd->msgid, cmd->seq, reason};
    link_queue(&a->link, f, nl_pack_nack(f, link_next_seq(&a->link), &m));
}

uint8_t app_flags(const app_t *a, uint32_t now_ms)
{
    uint8_t flags = 0;
    if (trig_filtered(&a->trig, now_ms))
        flags |= NL_DIST_FLAG_VALID;
    if ((uint32_t)(now_ms - a->trig.last_valid_ms) > TRIG_STALE_MS)
        flags |= NL_DIST_FLAG_STALE;
    if (lidar_faulty(&a->lidar))
        flags |= NL_DIST_FLAG_SENSOR_FAULT;
    if (lidar_resetting(&a->lidar))
        flags |= NL_DIST_FLAG_RESETTING;
    return flags;
}

static void app_send_distance(app_t *a, uint32_t now_ms)
{
    uint8_t f[NL_MAX_FRAME];
    nl_distance_t d;
    d.time_ms = a->last.time_ms;
    d.distance_cm = app_clamp_cm(trig_filtered(&a->trig, now_ms));
    d.raw_cm = a->last.reject == LIDAR_OK ? a->last.cm : 0;
    d.signal = a->last.signal;
    d.flags = app_flags(a, now_ms);
    link_queue(&a->link, f, nl_pack_distance(f, link_next_seq(&a->link), &d));
}

static void app_send_health(app_t *a, uint32_t now_ms)
{
    uint8_t f[NL_MAX_FRAME];
    nl_health_t h;
    h.time_ms = now_ms;
    h.i2c_errors = a->lidar.i2c_errors;
    h.sensor_resets = a->lidar.resets;
    h.invalid_readings = a->lidar.invalid;
    h.measure_rate_hz = a->last_rate_hz;
    h.tx_dropped = a->link.tx_dropped;
    h.rx_rejected = link_rx_rejected(&a->link);
    h.mode = a->mode.mode;
    h.flags = app_flags(a, now_ms);
    /* every downlink byte not in a delivered frame: outside frames, or lost to a full ring */
    h.rx_garbage = (uint16_t)(a->link.rx.garbage_bytes + uart_rx_lost());
    h.rx_unsigned = a->sign.unsigned_frames;
    h.rx_bad_signature = a->sign.bad_signature;
    h.rx_replayed = a->sign.replayed;
    h.rx_old = a->sign.old;
    h.rx_throttled = a->sign.throttled;
    h.key_state = sign_key_state(&a->sign, now_ms);
    h.stamp_floor_lo = sign_floor_lo(&a->sign);
    h.stamp_floor_hi = sign_floor_hi(&a->sign);
    link_queue(&a->link, f, nl_pack_health(f, link_next_seq(&a->link), &h));
}

/* ---- downlink commands -------------------------------------------------- */

typedef struct {
    app_t *app;
    uint32_t now_ms;
} app_rx_ctx_t;

static void app_cmd_set_mode(app_t *a, uint32_t now_ms, const nl_frame_t *f)
{
    nl_set_mode_t m;
    nl_unpack_set_mode(f->payload, &m);
    if (m.mode != NL_OP_MODE_ACTIVE && m.mode != NL_OP_MODE_PASSIVE) {
        app_send_nack(a, now_ms, f, NL_NACK_REASON_BAD_VALUE);
        return;
    }
    if (m.mode == NL_OP_MODE_ACTIVE)
        trig_rearm(&a->trig);
    mode_set(&a->mode, m.mode);
    app_send_ack(a, now_ms, f);
    app_send_mode(a, now_ms, NL_MODE_REASON_COMMAND);
}

static void app_cmd_set_config(app_t *a, uint32_t now_ms, const nl_frame_t *f)
{
    nl_set_config_t m;
    nl_unpack_set_config(f->payload, &m);
    settings_t s;
    s.threshold_cm[0] = m.threshold1_cm;
    s.threshold_cm[1] = m.threshold2_cm;
    s.threshold_cm[2] = m.threshold3_cm;
    s.hysteresis_cm = m.hysteresis_cm;
    s.safety_cm = m.safety_cm;
    s.distance_rate_hz = m.distance_rate_hz;
    if (!settings_valid(&s)) {
        app_send_nack(a, now_ms, f, NL_NACK_REASON_BAD_VALUE);
        return;
    }
    /* Moving the thresholds between the first and the third trigger would
     * give the ground station frames at inconsistent distances. */
    uint8_t fired = trig_fired(&a->trig);
    if (a->mode.mode == NL_OP_MODE_ACTIVE && fired > 0 && fired < 3) {
        app_send_nack(a, now_ms, f, NL_NACK_REASON_BAD_STATE);
        return;
    }
    /* Blocks for the EEPROM writes of the changed bytes (3.4 ms each, 48 ms
     * at most): acceptable for a set-up command, well within the watchdog. */
    if (!settings_save(&s)) {
        app_send_nack(a, now_ms, f, NL_NACK_REASON_STORAGE);
        return;
    }
    a->cfg = s;
    trig_config_t tc;
    app_trig_config(&s, &tc);
    trig_configure(&a->trig, &tc);
    app_send_ack(a, now_ms, f);
    app_send_config(a, now_ms);
}

static void app_cmd_set_key(app_t *a, uint32_t now_ms, const nl_frame_t *f)
{
    if (!sign_pairing_open(&a->sign, now_ms)) {
        app_send_nack(a, now_ms, f, NL_NACK_REASON_BAD_STATE);
        return;
    }
    /* key_0..key_7 are the key bytes as little-endian words: the payload is the key itself
     * (unpacking into words and back costs 300 bytes of flash). Blocks for up to 51 EEPROM
     * byte writes (key record and both marks, 3.4 ms each: 173 ms) inside the 250 ms watchdog;
     * only in the pairing window, on the bench. */
    if (!sign_set_key(&a->sign, f->payload)) {
        app_send_nack(a, now_ms, f, NL_NACK_REASON_STORAGE);
        return;
    }
    app_send_ack(a, now_ms, f);
}

static void app_on_frame(void *ctx, const nl_frame_t *frame)
{
    app_rx_ctx_t *c = (app_rx_ctx_t *)ctx;
    app_t *a = c->app;
    uint8_t len;
    uint8_t crc_extra;
    nl_frame_t cmd = *frame;
    const nl_frame_t *f = &cmd;
    if (nl_message_is_downlink(frame->msgid) && nl_message_info(frame->msgid, &len, &crc_extra)) {
        /* Pairing (jumper at boot, XBee unplugged) is the one time the Nano may have no key yet:
         * SET_KEY is taken signed or not while the window is open. */
        uint8_t pairing = frame->msgid == NL_MSG_SET_KEY && sign_pairing_open(&a->sign, c->now_ms);
        if (!pairing) {
            sign_result_t r = sign_check(&a->sign, frame, c->now_ms);
            if (r == SIGN_STORAGE) {
                app_send_nack(a, c->now_ms, frame, NL_NACK_REASON_STORAGE);
                return;
            }
            if (r != SIGN_OK)
                return; /* counted; no answer to a stranger */
        }
        cmd.len = len; /* the fields only, the signature block checked */
    }
    /* No length check here: the decoder delivers only frames of exactly their message's length
     * (or that + the signature block, removed above for commands): SPEC.md 6, fuzzed. */
    switch (f->msgid) {
    case NL_MSG_SET_MODE:
        app_cmd_set_mode(a, c->now_ms, f);
        break;
    case NL_MSG_SET_CONFIG:
        app_cmd_set_config(a, c->now_ms, f);
        break;
    case NL_MSG_GET_CONFIG:
        app_send_ack(a, c->now_ms, f);
        app_send_config(a, c->now_ms);
        break;
    case NL_MSG_PING:
        app_send_ack(a, c->now_ms, f);
        break;
    case NL_MSG_SET_KEY:
        app_cmd_set_key(a, c->now_ms, f);
        break;
    default: /* an uplink message sent to us: not a command */
        a->link.rx_refused++;
        app_send_nack(a, c->now_ms, f, NL_NACK_REASON_UNKNOWN_COMMAND);
        break;
    }
}

/* ---- main loop ---------------------------------------------------------- */

uint8_t app_reset_cause(uint8_t mcusr, uint8_t r2, uint16_t boot_version)
{
    const uint8_t known = NL_RESET_CAUSE_POWER_ON | NL_RESET_CAUSE_EXTERNAL | NL_RESET_CAUSE_BROWN_OUT |
                          NL_RESET_CAUSE_WATCHDOG;
    if (mcusr)
        return mcusr & known; /* no bootloader, or one that leaves MCUSR alone */
    /* 0xFFFF: erased flash, no Optiboot there */
    if (boot_version >= 0x0406u && boot_version != 0xFFFFu)
        return r2 & known;
    return 0;
}

void app_init(app_t *a, uint32_t now_ms, uint8_t reset_cause, uint8_t pair_jumper)
{
    a->settings_loaded = settings_load(&a->cfg);
    sign_init(&a->sign, now_ms, pair_jumper);
    trig_config_t tc;
    app_trig_config(&a->cfg, &tc);
    trig_init(&a->trig, &tc);
    a->trig.last_valid_ms = now_ms - TRIG_STALE_MS - 1u; /* nothing valid yet */
    mode_init(&a->mode);
    lidar_init(&a->lidar, now_ms);
    link_init(&a->link);
    a->last.time_ms = now_ms;
    a->last.cm = 0;
    a->last.raw_cm = 0;
    a->last.signal = 0;
    a->last.status = 0;
    a->last.reject = LIDAR_REJ_BUS;
    a->measurements = 0;
    a->last_rate_hz = 0;
    a->next_distance_ms = now_ms;
    a->next_health_ms = now_ms + HEALTH_PERIOD_MS;

    uint8_t f[NL_MAX_FRAME];
    nl_boot_t b;
    b.time_ms = now_ms;
    b.fw_major = FW_VERSION_MAJOR;
    b.fw_minor = FW_VERSION_MINOR;
    b.fw_patch = FW_VERSION_PATCH;
    b.protocol_version = NL_PROTOCOL_VERSION;
    b.layout_hash = NL_LAYOUT_HASH;
    b.reset_cause = reset_cause;
    link_queue(&a->link, f, nl_pack_boot(f, link_next_seq(&a->link), &b));
    app_send_mode(a, now_ms, NL_MODE_REASON_BOOT);
    app_send_config(a, now_ms);
    link_poll(&a->link, now_ms);
}

static void app_on_reading(app_t *a, uint32_t now_ms, const lidar_reading_t *r)
{
    a->last = *r;
    if (r->reject != LIDAR_REJ_BUS)
        a->measurements++;
    uint8_t fired = trig_update(&a->trig, r->time_ms, r->reject == LIDAR_OK, r->cm);
    if (fired && a->mode.mode == NL_OP_MODE_ACTIVE) {
        nl_trigger_t t;
        t.time_ms = r->time_ms;
        t.index = fired;
        t.threshold_cm = a->cfg.threshold_cm[fired - 1];
        t.measured_cm = app_clamp_cm(trig_estimate(&a->trig));
        link_send_trigger(&a->link, &t, now_ms);
        if (mode_on_trigger(&a->mode, fired))
            app_send_mode(a, now_ms, NL_MODE_REASON_THIRD_TRIGGER);
    }
}

uint8_t app_step(app_t *a, uint32_t now_ms)
{
    lidar_reading_t r;
    if (lidar_poll(&a->lidar, now_ms, &r))
        app_on_reading(a, now_ms, &r);

    uint16_t filtered = trig_filtered(&a->trig, now_ms);
    if (mode_safety_due(&a->mode, now_ms, filtered, a->cfg.safety_cm)) {
        uint8_t f[NL_MAX_FRAME];
        nl_safety_t s = {now_ms, app_clamp_cm(filtered), a->cfg.safety_cm};
        link_queue(&a->link, f, nl_pack_safety(f, link_next_seq(&a->link), &s));
    }

    if (a->cfg.distance_rate_hz && (int32_t)(now_ms - a->next_distance_ms) >= 0) {
        uint16_t period = (uint16_t)(1000u / a->cfg.distance_rate_hz);
        app_send_distance(a, now_ms);
        a->next_distance_ms += period;
        if ((int32_t)(now_ms - a->next_distance_ms) >= 0)
            a->next_distance_ms = now_ms + period; /* fell behind: restart the cadence */
    }

    uint8_t health = 0;
    if ((int32_t)(now_ms - a->next_health_ms) >= 0) {
        a->last_rate_hz = (uint16_t)(((uint32_t)a->measurements * 1000u) / HEALTH_PERIOD_MS);
        a->measurements = 0;
        app_send_health(a, now_ms);
        a->next_health_ms += HEALTH_PERIOD_MS;
        if ((int32_t)(now_ms - a->next_health_ms) >= 0)
            a->next_health_ms = now_ms + HEALTH_PERIOD_MS;
        health = 1;
    }

    /* Commands last: checking a signature blocks the loop for 24 ms (sha256.h), a SET_CONFIG for
     * up to 100 ms more. Done before the LIDAR poll, that time would count against the
     * measurement started with this pass's (then stale) now_ms and end in a busy timeout; done
     * here, the next pass polls with a fresh time and finds the measurement finished. */
    app_rx_ctx_t ctx = {a, now_ms};
    link_receive(&a->link, APP_RX_PER_PASS, app_on_frame, &ctx);

    link_poll(&a->link, now_ms);
    return health;
}
