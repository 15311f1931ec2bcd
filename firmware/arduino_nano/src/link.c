/* link.c - transmit ring, TRIGGER repeats, downlink (see link.h). */
#include "link.h"

#include "uart.h"

#define LINK_MASK (LINK_TX_BUF_SIZE - 1u)

void link_init(link_t *l)
{
    l->head = 0;
    l->tail = 0;
    l->seq = 0;
    l->tx_dropped = 0;
    l->rx_refused = 0;
    for (uint8_t i = 0; i < LINK_TRIGGER_SLOTS; i++)
        l->trig[i].left = 0;
    nl_decoder_init(&l->rx);
    /* A copy of the frame just before goes on to the signature check like any other frame: a
     * copy of a signed command is a replay (rx_replayed), of an unsigned one unsigned again.
     * Dropped here, a stranger's replay right after the same replay was refused uncounted. */
    l->rx.keep_duplicates = 1;
}

uint8_t link_next_seq(link_t *l)
{
    return l->seq++;
}

uint8_t link_tx_used(const link_t *l)
{
    return (uint8_t)(l->head - l->tail);
}

static uint8_t link_free(const link_t *l)
{
    return (uint8_t)(LINK_TX_BUF_SIZE - link_tx_used(l));
}

static void link_put(link_t *l, const uint8_t *frame, uint8_t len)
{
    uint8_t head = l->head;
    for (uint8_t i = 0; i < len; i++)
        l->buf[(uint8_t)(head + i) & LINK_MASK] = frame[i];
    l->head = (uint8_t)(head + len);
}

uint8_t link_queue(link_t *l, const uint8_t *frame, uint8_t len)
{
    if ((uint16_t)len + LINK_TRIGGER_RESERVE > link_free(l)) {
        l->tx_dropped++;
        return 0;
    }
    link_put(l, frame, len);
    return 1;
}

/* Queue one copy if it fits (the reserve is TRIGGER's to use). */
static uint8_t link_queue_trigger_copy(link_t *l, const nl_trigger_t *msg)
{
    if (link_free(l) < LINK_TRIGGER_FRAME_LEN)
        return 0;
    uint8_t frame[LINK_TRIGGER_FRAME_LEN];
    uint8_t len = nl_pack_trigger(frame, link_next_seq(l), msg);
    link_put(l, frame, len);
    return 1;
}

uint8_t link_send_trigger(link_t *l, const nl_trigger_t *msg, uint32_t now_ms)
{
    for (uint8_t i = 0; i < LINK_TRIGGER_SLOTS; i++) {
        link_trigger_slot_t *s = &l->trig[i];
        if (s->left)
            continue;
        s->msg = *msg;
        s->left = NL_TRIGGER_REPEAT;
        s->due_ms = now_ms;
        link_poll(l, now_ms);
        return 1;
    }
    return 0;
}

uint8_t link_triggers_pending(const link_t *l)
{
    uint8_t n = 0;
    for (uint8_t i = 0; i < LINK_TRIGGER_SLOTS; i++)
        n += l->trig[i].left;
    return n;
}

void link_poll(link_t *l, uint32_t now_ms)
{
    for (uint8_t i = 0; i < LINK_TRIGGER_SLOTS; i++) {
        link_trigger_slot_t *s = &l->trig[i];
        if (!s->left || (int32_t)(now_ms - s->due_ms) < 0)
            continue;
        if (!link_queue_trigger_copy(l, &s->msg))
            continue; /* no room yet: stays due, retried next pass */
        s->left--;
        /* Copies are spaced from when they actually went into the ring, so
         * a delayed copy does not pull the next one closer than the spacing. */
        s->due_ms = now_ms + NL_TRIGGER_REPEAT_MS;
    }

    uint8_t room = uart_tx_room();
    while (room && l->tail != l->head) {
        uart_tx_byte(l->buf[l->tail & LINK_MASK]);
        l->tail++;
        room--;
    }
}

void link_receive(link_t *l, uint8_t max, nl_frame_handler_t on_frame, void *ctx)
{
    while (max--) {
        int16_t c = uart_rx_byte();
        if (c < 0)
            break;
        nl_decoder_feed(&l->rx, (uint8_t)c, on_frame, ctx);
    }
}

uint16_t link_rx_rejected(const link_t *l)
{
    return (uint16_t)(nl_decoder_rejected(&l->rx) + l->rx_refused);
}
