/*
 * uart_avr.c - uart.h on the ATmega328P: USART0 with its own receive and
 * transmit rings (this replaces the core's HardwareSerial).
 *
 * Why not HardwareSerial: its receive interrupt drops a byte silently when
 * its 64-byte ring is full, and that happens: a mac check blocks the loop
 * for 24 ms (sha256.h), in which 138 bytes can arrive at 57600 baud. A
 * stranger's flood lost 248 of 1600 frames that way on the rig, uncounted.
 * Here the interrupt counts every byte it cannot keep (a full ring, or a
 * hardware overrun), and HEALTH.rx_garbage reports them with the decoder's
 * stray bytes: every downlink byte is in a delivered frame or counted.
 * Also 500 bytes of flash and 40 bytes of RAM less than HardwareSerial
 * (no Print/Stream vtable).
 *
 * Rings with uint8_t indices: the receive head and the transmit tail are
 * the ones the interrupts write, so only they are volatile.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "uart.h"

#define UART_RX_SIZE 64u /* powers of two, at most 256 */
#define UART_TX_SIZE 64u
#define UART_RX_MASK (UART_RX_SIZE - 1u)
#define UART_TX_MASK (UART_TX_SIZE - 1u)

/* The main loop publishes an index only after its buffer access: the compiler must not move the
 * access past the index store (an interrupt could then read a byte not yet written, or overwrite
 * one not yet read). The interrupts need none: the main loop cannot run inside them. */
#define UART_BARRIER() __asm__ __volatile__("" ::: "memory")

static uint8_t uart_rx_buf[UART_RX_SIZE];
static volatile uint8_t uart_rx_head; /* written by the interrupt */
static uint8_t uart_rx_tail;
static volatile uint16_t uart_rx_lost_bytes; /* written by the interrupt, read with interrupts off */

static uint8_t uart_tx_buf[UART_TX_SIZE];
static uint8_t uart_tx_head;
static volatile uint8_t uart_tx_tail; /* written by the interrupt */

void uart_init(uint32_t baud)
{
    /* Double speed: UBRR 34 gives 57 143 baud at 16 MHz (-0.8 %; without U2X, 58 824: +2.1 %). */
    uint16_t ubrr = (uint16_t)((F_CPU / 4u / baud - 1u) / 2u);
    UCSR0A = _BV(U2X0);
    UBRR0H = (uint8_t)(ubrr >> 8);
    UBRR0L = (uint8_t)ubrr;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

/* 49 instructions (avr-objdump), under 5 us at 16 MHz; a byte arrives every 174 us at 57600. */
ISR(USART_RX_vect)
{
    uint8_t overrun = UCSR0A & _BV(DOR0); /* a byte lost before this one: the interrupt came late */
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)((uart_rx_head + 1u) & UART_RX_MASK);
    uint16_t lost = uart_rx_lost_bytes;
    if (overrun)
        lost++;
    if (next == uart_rx_tail) {
        lost++;
    } else {
        uart_rx_buf[uart_rx_head] = c;
        uart_rx_head = next;
    }
    uart_rx_lost_bytes = lost;
}

ISR(USART_UDRE_vect)
{
    uint8_t t = uart_tx_tail;
    if (t == uart_tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = uart_tx_buf[t];
    uart_tx_tail = (uint8_t)((t + 1u) & UART_TX_MASK);
}

uint8_t uart_tx_room(void)
{
    return (uint8_t)((uart_tx_tail - uart_tx_head - 1u) & UART_TX_MASK);
}

void uart_tx_byte(uint8_t b)
{
    uart_tx_buf[uart_tx_head] = b;
    UART_BARRIER();
    uart_tx_head = (uint8_t)((uart_tx_head + 1u) & UART_TX_MASK);
    UCSR0B |= _BV(UDRIE0); /* the interrupt turns itself off when the ring is empty */
}

int16_t uart_rx_byte(void)
{
    uint8_t t = uart_rx_tail;
    if (t == uart_rx_head)
        return -1;
    uint8_t c = uart_rx_buf[t];
    UART_BARRIER();
    uart_rx_tail = (uint8_t)((t + 1u) & UART_RX_MASK);
    return c;
}

uint16_t uart_rx_lost(void)
{
    uint16_t n;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        n = uart_rx_lost_bytes;
    }
    return n;
}
