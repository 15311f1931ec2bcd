/*
 * app.h - the trigger unit's main-loop logic, with no Arduino dependency:
 * LIDAR driver -> trigger filter -> modes -> frames on the link, and the
 * downlink commands. main.cpp only feeds it the time; the host tests run
 * it whole over the fake bus, fake UART and fake EEPROM.
 *
 * Uplink, per messages.json:
 *   BOOT (reset cause), then MODE (ACTIVE, BOOT), then CONFIG, at start;
 *   TRIGGER x NL_TRIGGER_REPEAT when a threshold fires (ACTIVE only);
 *   MODE when the mode changes; SAFETY (PASSIVE, under the safety distance);
 *   DISTANCE at settings.distance_rate_hz; HEALTH every HEALTH_PERIOD_MS.
 * Downlink: SET_MODE, SET_CONFIG, GET_CONFIG, PING, SET_KEY, each answered
 * with ACK (then MODE / CONFIG) or NACK; only signed ones (sign.h) are
 * carried out, the others are counted in HEALTH and get no answer.
 */
#ifndef APP_H
#define APP_H

#include <stdint.h>

#include "lidar.h"
#include "link.h"
#include "mode.h"
#include "settings.h"
#include "sign.h"
#include "trig.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    lidar_t lidar;
    trig_t trig;
    mode_state_t mode;
    settings_t cfg;
    link_t link;
    sign_t sign;
    lidar_reading_t last;      /* last completed measurement */
    uint32_t next_distance_ms; /* when the next DISTANCE is due */
    uint32_t next_health_ms;   /* when the next HEALTH is due */
    uint16_t measurements;     /* completed in the current HEALTH period */
    uint16_t last_rate_hz;     /* measurements in the last HEALTH period, per second */
    uint8_t settings_loaded;   /* 1: EEPROM copy used; 0: defaults */
} app_t;

/* reset_cause: NL_RESET_CAUSE_* bits (the MCUSR bits at boot);
 * pair_jumper: the PAIR jumper is in (opens the pairing window). */
void app_init(app_t *a, uint32_t now_ms, uint8_t reset_cause, uint8_t pair_jumper);

/* One pass of the main loop. Returns 1 when a HEALTH went out (the caller
 * blinks the LED with it). */
uint8_t app_step(app_t *a, uint32_t now_ms);

/* The NL_RESET_CAUSE_* bits for BOOT, from MCUSR as the start-up code found it, r2 as the
 * bootloader left it, and the bootloader's version word (the last word of flash). A
 * bootloader that clears MCUSR hides the cause; Optiboot passes it in r2 from version 4.6
 * on, but the Optiboot 4.4 that Arduino ships for the Nano does not, and r2 then holds
 * junk: 0 (unknown) is reported rather than a made-up watchdog or brown-out. */
uint8_t app_reset_cause(uint8_t mcusr, uint8_t r2, uint16_t boot_version);

/* DIST_FLAG_* state of the sensor and filter now. */
uint8_t app_flags(const app_t *a, uint32_t now_ms);

#ifdef __cplusplus
}
#endif

#endif /* APP_H */
