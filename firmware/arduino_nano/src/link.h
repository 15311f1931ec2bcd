/*
 * link.h - the XBee link: frame-level transmit ring, TRIGGER repeats and
 * the downlink decoder. Plain C over uart.h, host-tested.
 *
 * Both ends of the ring run in the main loop (the UART interrupts belong
 * to uart_avr.c), so nothing here is volatile.
 */
#ifndef LINK_H
#define LINK_H

#include <stdint.h>

#include "config.h"
#include "nanolink.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Bytes kept free for TRIGGER frames. */
#define LINK_TRIGGER_FRAME_LEN (NL_TRIGGER_LEN + NL_OVERHEAD)
#define LINK_TRIGGER_RESERVE (LINK_TRIGGER_RESERVE_FRAMES * LINK_TRIGGER_FRAME_LEN)

/* TRIGGERs whose copies are still to be sent. Three thresholds fire at
 * least one confirmation (TRIG_CONFIRM_N readings) apart and their copies
 * take 2 x NL_TRIGGER_REPEAT_MS; a fourth slot covers a re-arm. */
#define LINK_TRIGGER_SLOTS 4

typedef struct {
    nl_trigger_t msg;
    uint8_t left;      /* copies still to send, 0 = free slot */
    uint32_t due_ms;   /* when the next copy is due */
} link_trigger_slot_t;

typedef struct {
    uint8_t buf[LINK_TX_BUF_SIZE];
    uint8_t head;          /* free-running write index */
    uint8_t tail;          /* free-running read index */
    uint8_t seq;           /* SEQ of the next uplink frame */
    uint16_t tx_dropped;   /* frames dropped for lack of room (never a TRIGGER) */
    uint16_t rx_refused;   /* well-formed frames refused by the command layer */
    link_trigger_slot_t trig[LINK_TRIGGER_SLOTS];
    nl_decoder_t rx;
} link_t;

void link_init(link_t *l);

/* Take the SEQ for a frame about to be packed. A frame dropped afterwards
 * keeps its SEQ used, so the receiver sees the gap. */
uint8_t link_next_seq(link_t *l);

/* Queue a packed non-TRIGGER frame. Returns 1 when queued; 0 when it did
 * not fit outside the TRIGGER reserve (dropped and counted). */
uint8_t link_queue(link_t *l, const uint8_t *frame, uint8_t len);

/* Send a TRIGGER NL_TRIGGER_REPEAT times, NL_TRIGGER_REPEAT_MS apart, the
 * first copy at once if the ring has room. The spacing is kept when the
 * copies enter the ring; behind a backlog they reach the radio closer
 * together (the copies are for radio losses, and receivers keep the first
 * of each (index, time_ms) anyway). Never dropped: a copy that does
 * not fit waits for room. Returns 0 only if every slot is busy, which the
 * trigger logic cannot cause (see LINK_TRIGGER_SLOTS). */
uint8_t link_send_trigger(link_t *l, const nl_trigger_t *msg, uint32_t now_ms);

/* TRIGGER copies still waiting (queued copies not counted). */
uint8_t link_triggers_pending(const link_t *l);

/* Queue due TRIGGER copies, then move queued bytes to the UART as far as
 * it has room. Call every pass. */
void link_poll(link_t *l, uint32_t now_ms);

/* Feed at most max received bytes to the decoder; on_frame is called for
 * each valid frame. */
void link_receive(link_t *l, uint8_t max, nl_frame_handler_t on_frame, void *ctx);

/* Bytes waiting in the ring. */
uint8_t link_tx_used(const link_t *l);

/* Downlink frames rejected: decoder rejections plus rx_refused. */
uint16_t link_rx_rejected(const link_t *l);

#ifdef __cplusplus
}
#endif

#endif /* LINK_H */
