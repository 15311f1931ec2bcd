/*
 * sha_bench.c - cycles of SHA-256 and of one command's HMAC-SHA256 on the ATmega328P, run on
 * simavr by `make -C firmware/arduino_nano bench-sha`. Timer 1 at clk/8 counts around each call
 * (x 8 = cycles; resolution 8 cycles); the result goes out on the UART as text. The flags are the
 * firmware's (-Os, -mcall-prologues, ...). A benchmark only: no test depends on its figures.
 */
#include <avr/io.h>
#include <stdio.h>
#include "sha256.h"
static void put(char c) { while (!(UCSR0A & (1 << UDRE0))); UDR0 = c; }
static void puts_(const char *s) { while (*s) put(*s++); }
static uint32_t timed_hmac(const uint8_t *key, const uint8_t *msg, uint16_t len, uint8_t *mac)
{
    TCNT1 = 0;
    hmac_sha256(key, 32, msg, len, mac);
    return 8UL * TCNT1;
}
int main(void)
{
    UBRR0 = 16; UCSR0A = 1 << U2X0; UCSR0B = 1 << TXEN0; UCSR0C = 3 << UCSZ00;
    TCCR1A = 0; TCCR1B = 2; /* clk/8 */
    static uint8_t block[64], key[32], mac[32], digest[32];
    static sha256_t s;
    for (uint8_t i = 0; i < 64; i++) block[i] = i;
    for (uint8_t i = 0; i < 32; i++) key[i] = (uint8_t)(0xA0 + i);
    sha256_init(&s);
    TCNT1 = 0;
    sha256_update(&s, block, 64); /* exactly one compression */
    uint32_t one_block = 8UL * TCNT1;
    TCNT1 = 0;
    sha256_final(&s, digest); /* padding block */
    uint32_t final = 8UL * TCNT1;
    /* the signed bytes of a SET_CONFIG (LEN..timestamp: 4 + 11 + 7), of a PING (4 + 0 + 7) */
    uint32_t set_config = timed_hmac(key, block, 22, mac);
    uint32_t ping = timed_hmac(key, block, 11, mac);
    char buf[160];
    snprintf(buf, sizeof buf, "sha256 cycles: one block %lu, final %lu; hmac of a signed SET_CONFIG %lu, of a PING %lu\n",
             (unsigned long)one_block, (unsigned long)final, (unsigned long)set_config, (unsigned long)ping);
    puts_(buf);
    for (;;) ;
}
