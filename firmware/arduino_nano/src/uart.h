/*
 * uart.h - the UART seam of link.c.
 *
 * On the Nano: USART0 with its own rings (uart_avr.c). In host tests: fake
 * buffers. uart_tx_byte() is only called when uart_tx_room() said there is
 * room, so it never blocks.
 */
#ifndef UART_H
#define UART_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

uint8_t uart_tx_room(void);    /* bytes that can be written without waiting */
void uart_tx_byte(uint8_t b);
int16_t uart_rx_byte(void);    /* next received byte, or -1 when none */
uint16_t uart_rx_lost(void);   /* received bytes dropped since boot (receive ring full, or the
                                  UART overran), wraps at 65535 */
void uart_init(uint32_t baud); /* 8N1 at baud; the receive interrupt on */

#ifdef __cplusplus
}
#endif

#endif /* UART_H */
