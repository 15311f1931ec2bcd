/* What the firmware pays for the codec: the decoder, every uplink packer and every downlink
   unpacker, linked for the ATmega328P with --gc-sections (make avr-check prints the size).
   Volatile sinks keep the optimiser from dropping the calls. */
#include "nanolink.h"

static volatile uint8_t sink;

static void on_frame(void *ctx, const nl_frame_t *f)
{
    nl_set_mode_t mode;
    nl_set_config_t config;
    (void)ctx;
    if (f->msgid == NL_MSG_SET_MODE) {
        nl_unpack_set_mode(f->payload, &mode);
        sink = mode.mode;
    } else if (f->msgid == NL_MSG_SET_CONFIG) {
        nl_unpack_set_config(f->payload, &config);
        sink = (uint8_t)config.threshold1_cm;
    }
}

int main(void)
{
    static nl_decoder_t decoder;
    uint8_t frame[NL_MAX_FRAME];
    nl_boot_t boot = {0, 1, 0, 0, NL_PROTOCOL_VERSION, NL_LAYOUT_HASH, NL_RESET_CAUSE_POWER_ON};
    nl_distance_t distance = {0, 0, 0, 0, 0};
    nl_trigger_t trigger = {0, 1, 150, 150};
    nl_mode_t mode = {0, NL_OP_MODE_ACTIVE, NL_MODE_REASON_BOOT};
    nl_health_t health = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
    nl_safety_t safety = {0, 0, 50};
    nl_ack_t ack = {0, 0, 0};
    nl_nack_t nack = {0, 0, 0, 0};
    nl_config_t config = {0, 150, 135, 120, 3, 50, 10};
    uint8_t seq = 0;

    nl_decoder_init(&decoder);
    for (;;) {
        nl_decoder_feed(&decoder, sink, on_frame, 0);
        sink = nl_pack_boot(frame, seq++, &boot);
        sink = nl_pack_distance(frame, seq++, &distance);
        sink = nl_pack_trigger(frame, seq++, &trigger);
        sink = nl_pack_mode(frame, seq++, &mode);
        sink = nl_pack_health(frame, seq++, &health);
        sink = nl_pack_safety(frame, seq++, &safety);
        sink = nl_pack_ack(frame, seq++, &ack);
        sink = nl_pack_nack(frame, seq++, &nack);
        sink = nl_pack_config(frame, seq++, &config);
        sink = frame[sink & 63];
    }
}
