/*
 * main.cpp - Arduino glue of the Nano trigger unit: reset cause, watchdog,
 * UART and Wire set-up, then app_step() forever. All logic is in app.c.
 *
 * Nothing but protocol frames may go out on the UART (it is the XBee link):
 * no Serial anywhere in this firmware (uart_avr.c drives the USART).
 */
#include <Arduino.h>
#include <avr/pgmspace.h>
#include <avr/wdt.h>
#include <util/delay.h>

#include "app.h"
#include "bus_wire.h"
#include "config.h"
#include "pins.h"
#include "uart.h"

/* Reset cause. avr-libc (<avr/wdt.h>) recommends reading and clearing
 * MCUSR and disabling the watchdog in .init3, before anything else runs:
 * after a watchdog reset the watchdog stays enabled at its shortest
 * period, and would reset again during the C start-up. Optiboot (the "new
 * bootloader") clears MCUSR itself; from version 4.6 on it passes the value
 * in r2, which .init0 saves before the start-up code uses r2 (the 4.4 that
 * Arduino ships does not: see app_reset_cause). Both variables live in
 * .noinit so the start-up code does not zero them. */
static uint8_t reset_mcusr __attribute__((section(".noinit")));
static uint8_t reset_r2 __attribute__((section(".noinit")));

extern "C" void reset_save_r2(void) __attribute__((naked, used, section(".init0")));
extern "C" void reset_save_r2(void)
{
    __asm__ __volatile__("sts %0, r2\n" : "=m"(reset_r2));
}

extern "C" void reset_read_mcusr(void) __attribute__((naked, used, section(".init3")));
extern "C" void reset_read_mcusr(void)
{
    reset_mcusr = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* NL_RESET_CAUSE_* have MCUSR's bit positions (PORF, EXTRF, BORF, WDRF). Optiboot keeps
 * its version in the last word of flash (0x7FFE); app_reset_cause() decides whether r2
 * can be believed. */
#if _BV(PORF) != NL_RESET_CAUSE_POWER_ON || _BV(EXTRF) != NL_RESET_CAUSE_EXTERNAL || \
    _BV(BORF) != NL_RESET_CAUSE_BROWN_OUT || _BV(WDRF) != NL_RESET_CAUSE_WATCHDOG
#error "NL_RESET_CAUSE_* must have MCUSR's bit positions"
#endif
static uint8_t reset_cause(void)
{
    return app_reset_cause(reset_mcusr, reset_r2, pgm_read_word(FLASHEND - 1));
}

static app_t app;
static uint8_t led_on;

void setup()
{
    uart_init(LINK_BAUD);
    bus_begin();
    pinMode(PIN_STATUS_LED, OUTPUT);
    /* PAIR jumper (D4 = PD4): input with pull-up, registers rather than pinMode/digitalRead
     * (their pin tables cost flash the budget lacks). */
    DDRD &= (uint8_t)~_BV(PIN_PAIR_JUMPER);
    PORTD |= _BV(PIN_PAIR_JUMPER);
    _delay_us(10); /* let the pull-up charge the pin (and a jumper wire) before it is read */
    uint8_t pair_jumper = (PIND & _BV(PIN_PAIR_JUMPER)) == 0;
    wdt_enable(WATCHDOG_PERIOD);
    app_init(&app, millis(), reset_cause(), pair_jumper);
}

/* One pass: at most ~0.6 ms (the trigger filter, 0.42 ms mean / 0.54 ms worst by `make
 * bench-trig`, plus two or three I2C transfers of ~0.1 ms at 400 kHz), most passes far less
 * (a STATUS poll). In simavr with the RIG's LIDAR model (2.8 ms a measurement) the firmware
 * completes 310 measurements/s. The watchdog (250 ms) only fires on a real hang. */
void loop()
{
    wdt_reset();
    if (app_step(&app, millis())) {
        led_on = !led_on;
        digitalWrite(PIN_STATUS_LED, led_on ? HIGH : LOW);
    }
}
