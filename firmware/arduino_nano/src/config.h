/*
 * config.h - every compile-time option of the Nano trigger unit, in one place.
 *
 * Each option is explained with its unit. Values the ground station can
 * change at run time (thresholds, hysteresis, safety distance, DISTANCE
 * rate) are NOT here: their defaults live in defaults.h and the values in
 * force live in EEPROM (settings.c). Pins are in pins.h.
 *
 * Impossible combinations are rejected by the #error checks at the end.
 */
#ifndef CONFIG_H
#define CONFIG_H

/* ---- Firmware identity -------------------------------------------------- */

/* Version reported in BOOT. Bump PATCH for fixes, MINOR for new behaviour
 * that keeps the protocol, MAJOR when the ground station must change. */
#define FW_VERSION_MAJOR 1
#define FW_VERSION_MINOR 0
#define FW_VERSION_PATCH 0

/* ---- UART / XBee link --------------------------------------------------- */

/* UART baud rate, bit/s, 8N1. Must equal the XBee's ATBD setting (ATBD 6 =
 * 57600) and the protocol's BAUD_DEFAULT. At 57600 the UART moves 5760
 * bytes/s: a DISTANCE frame (17 bytes) takes 3.0 ms on the wire. */
#define LINK_BAUD 57600UL

/* Size of the frame-level transmit ring buffer, bytes. A power of two no
 * larger than 128 so that free-running uint8_t indices wrap by themselves
 * and the fill level (head - tail) fits a uint8_t. It sits in
 * front of the USART driver's 64-byte ring (uart_avr.c); frames that do not fit are
 * dropped whole (never truncated) and counted in HEALTH.tx_dropped. */
#define LINK_TX_BUF_SIZE 128

/* Room kept free for TRIGGER frames, in frames. Every other frame is only
 * queued if, after it, this many TRIGGER frames still fit. A TRIGGER copy
 * that still does not fit waits in its own table (link.c) until it does:
 * TRIGGERs are delayed at worst, never dropped. */
#define LINK_TRIGGER_RESERVE_FRAMES 2

/* ---- Signed downlink (protocol/SPEC.md section 11, sign.c) ---------------- */

/* Links whose newest timestamp is kept in RAM (7 bytes each). A link id
 * beyond them takes the slot taken longest ago; the forgotten link must
 * then sign above every timestamp accepted since boot, so forgetting never
 * opens a replay. One ground station uses one link id. */
#define SIGN_STREAMS 4

/* Pairing window, ms: with the PAIR jumper (pins.h) in at boot, SET_KEY is
 * carried out during this long after boot (or until one succeeded). Long
 * enough to start `groundstation pair` after plugging the USB cable in;
 * short, because a jumper forgotten in would let anyone on the radio set a
 * key after every reset during that window. */
#define SIGN_PAIRING_WINDOW_MS 120000UL

/* ---- LIDAR-Lite v3 ------------------------------------------------------ */

/* 7-bit I2C address of the LIDAR-Lite v3 (factory default). */
#define LIDAR_I2C_ADDR 0x62

/* I2C clock, Hz. The LIDAR-Lite v3 supports fast mode (400 kHz); a register
 * write then takes about 75 us, a 2-byte read about 125 us, so the bus is a
 * small part of each measurement. Use 100000 with long wires or weak
 * pull-ups (see docs/hardware.md). */
#define LIDAR_I2C_CLOCK_HZ 400000UL

/* Wire timeout, us. Bounds every Wire transfer (Wire.setWireTimeout); a
 * stuck bus costs at most this long per transfer and the TWI hardware is
 * reset. Far below the watchdog period. */
#define LIDAR_WIRE_TIMEOUT_US 3000UL

/* Longest wait for STATUS bit 0 (busy) to clear after ACQ_COMMAND, ms. A
 * measurement at the maximum acquisition count with a weak return takes
 * about 20 ms; longer means the sensor hung. */
#define LIDAR_BUSY_TIMEOUT_MS 25

/* One measurement in this many uses receiver bias correction (ACQ_COMMAND
 * 0x04, slower); the others use 0x03. Garmin recommends at least one in
 * 100. The first measurement after every reset is always bias-corrected. */
#define LIDAR_BIAS_EVERY 100

/* Readings outside [LIDAR_MIN_CM, LIDAR_MAX_CM] are rejected, cm. The v3 is
 * specified from 5 cm to 40 m. */
#define LIDAR_MIN_CM 5
#define LIDAR_MAX_CM 4000

/* Consecutive failures (bus error, busy timeout, process error, unhealthy,
 * corrupt reading) before a soft reset. */
#define LIDAR_MAX_FAILURES 8

/* Consecutive zero distances before a soft reset: a v3 that lost its
 * configuration or locked up keeps reporting 0 cm. */
#define LIDAR_MAX_ZERO_RUN 5

/* Time given to the sensor to restart after a soft reset or power-up, ms
 * (the v3 needs about 22 ms). The driver does not block meanwhile. */
#define LIDAR_RESET_WAIT_MS 30

/* Readings thrown away after a reset, while the receiver settles. */
#define LIDAR_DISCARD_AFTER_RESET 3

/* Period of the rewrite of the configuration registers, ms, in case the
 * sensor browned out and came back with its defaults. */
#define LIDAR_CONFIG_REWRITE_MS 2000

/* Acquisition configuration written at start-up and every
 * LIDAR_CONFIG_REWRITE_MS. These are Garmin's "default, balanced" mode:
 * SIG_COUNT_VAL (0x02) = 0x80 acquisitions, ACQ_CONFIG_REG (0x04) = 0x08,
 * THRESHOLD_BYPASS (0x1c) = 0x00. For more speed at short range, Garmin's
 * "short range, high speed" mode uses SIG_COUNT_VAL = 0x1d. */
#define LIDAR_SIG_COUNT_VAL 0x80
#define LIDAR_ACQ_CONFIG 0x08
#define LIDAR_THRESHOLD_BYPASS 0x00

/* Read the signal strength (register 0x0e) after each measurement (one more
 * I2C read, ~125 us) so that DISTANCE reports it. 0 to skip. */
#define LIDAR_READ_SIGNAL 1

/* ---- Trigger filter ----------------------------------------------------- */

/* Length of the running median over valid readings, samples (odd). The
 * median is the robust reference: it ignores up to (N-1)/2 wild readings
 * in its window, it is the distance DISTANCE and SAFETY report, and the
 * trend fit below excludes readings far from it. */
#define TRIG_MEDIAN_N 7

/* Trend fit: a least-squares line over the last TRIG_FIT_N valid readings
 * (outliers excluded), evaluated TRIG_FIT_LEAD samples ahead of the newest,
 * is the distance the triggers compare with their thresholds. Why: at
 * 100 Hz the sensor's +-2.5 cm noise and a median's lag cannot both be kept
 * inside +-3 cm of the threshold while moving; a line over 32 readings has
 * no lag at constant speed and about 0.9 cm of noise. The lead of one
 * sample makes up for the average delay of the confirmation below. */
#define TRIG_FIT_N 32
#define TRIG_FIT_LEAD 1

/* Outliers in the fit: the medians of the oldest and of the newest
 * TRIG_MEDIAN_N readings of the window define a robust line; a reading
 * further than TRIG_RESIDUAL_CM (4 sigma) from it is replaced by the
 * line's value. When the two medians differ by more than TRIG_OUTLIER_CM
 * the window holds a jump (an object entered or left the beam) and there
 * is no estimate until it has passed: 40 cm over 25 readings allows
 * 1.6 m/s at 100 Hz (measured: all three TRIGGERs up to 1.4 m/s, none from 2 m/s; README). */
#define TRIG_OUTLIER_CM 40
#define TRIG_RESIDUAL_CM 10

/* N-of-M confirmation: a threshold fires when at least TRIG_CONFIRM_N of
 * the last TRIG_CONFIRM_M estimates are at or under it (M <= 8). */
#define TRIG_CONFIRM_N 2
#define TRIG_CONFIRM_M 3

/* A filter that saw no valid reading for this long is emptied, ms, so that
 * a decision is never made on old data. DISTANCE then says STALE. */
#define TRIG_STALE_MS 200

/* ---- Modes, reports ----------------------------------------------------- */

/* HEALTH period, ms. */
#define HEALTH_PERIOD_MS 1000

/* ---- Watchdog ----------------------------------------------------------- */

/* Watchdog period (avr-libc WDTO_* constant). The main loop resets it every
 * pass; one pass is well under 2 ms, the longest blocking call being a
 * Wire transfer bounded by LIDAR_WIRE_TIMEOUT_US, or the EEPROM write of a
 * SET_CONFIG (~50 ms, only while configuring). */
#define WATCHDOG_PERIOD WDTO_250MS

/* ---- Checks ------------------------------------------------------------- */

#if (LINK_TX_BUF_SIZE & (LINK_TX_BUF_SIZE - 1)) != 0 || LINK_TX_BUF_SIZE > 128
#error "LINK_TX_BUF_SIZE must be a power of two <= 128 (uint8_t indices, fill level in a uint8_t)"
#endif
#if LINK_TX_BUF_SIZE < 64 + 16 * LINK_TRIGGER_RESERVE_FRAMES
#error "LINK_TX_BUF_SIZE must hold a maximum frame plus the TRIGGER reserve"
#endif
#if (TRIG_MEDIAN_N % 2) == 0 || TRIG_MEDIAN_N < 3 || TRIG_MEDIAN_N > 15
#error "TRIG_MEDIAN_N must be odd, 3..15"
#endif
#if TRIG_FIT_N < 8 || TRIG_FIT_N > 32 || TRIG_FIT_N < TRIG_MEDIAN_N
#error "TRIG_FIT_N must be 8..32 (int32 sums) and at least TRIG_MEDIAN_N"
#endif
#if TRIG_OUTLIER_CM + TRIG_RESIDUAL_CM > 60 || TRIG_RESIDUAL_CM > TRIG_OUTLIER_CM
#error "need TRIG_RESIDUAL_CM <= TRIG_OUTLIER_CM and their sum <= 60 (16-bit x*y products in trig.c)"
#endif
#if TRIG_CONFIRM_M > 8 || TRIG_CONFIRM_N > TRIG_CONFIRM_M || TRIG_CONFIRM_N < 1
#error "need 1 <= TRIG_CONFIRM_N <= TRIG_CONFIRM_M <= 8"
#endif
#if LIDAR_MIN_CM < 5 || LIDAR_MAX_CM > 4000 || LIDAR_MIN_CM >= LIDAR_MAX_CM
#error "LIDAR range must lie within the v3's 5..4000 cm"
#endif
#if LIDAR_BIAS_EVERY < 1 || LIDAR_BIAS_EVERY > 100
#error "LIDAR_BIAS_EVERY must be 1..100 (Garmin: bias correction at least every 100)"
#endif
#if LIDAR_I2C_CLOCK_HZ > 400000UL
#error "the LIDAR-Lite v3 supports at most 400 kHz I2C"
#endif
#if LIDAR_WIRE_TIMEOUT_US >= 100000UL
#error "LIDAR_WIRE_TIMEOUT_US must stay far below the watchdog period"
#endif
#if SIGN_STREAMS < 1 || SIGN_STREAMS > 16
#error "SIGN_STREAMS must be 1..16"
#endif
#if SIGN_PAIRING_WINDOW_MS < 10000UL || SIGN_PAIRING_WINDOW_MS > 600000UL
#error "SIGN_PAIRING_WINDOW_MS must be 10 s..10 min"
#endif
#if LIDAR_MAX_FAILURES < 1 || LIDAR_MAX_ZERO_RUN < 1
#error "LIDAR_MAX_FAILURES and LIDAR_MAX_ZERO_RUN must be >= 1"
#endif

#endif /* CONFIG_H */
