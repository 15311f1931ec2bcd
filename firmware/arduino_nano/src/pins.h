/*
 * pins.h - Arduino Nano pin map (see docs/hardware.md for the wiring).
 *
 * The LIDAR-Lite v3 uses the hardware TWI pins and the XBee the hardware
 * UART, so most entries only document what the core's Wire and Serial use.
 */
#ifndef PINS_H
#define PINS_H

#define PIN_UART_RX 0     /* D0 <- XBee DOUT (through the level shifter); also the USB chip */
#define PIN_UART_TX 1     /* D1 -> XBee DIN (through the level shifter); also the USB chip */
#define PIN_LIDAR_SDA A4  /* TWI SDA, LIDAR-Lite v3 blue wire */
#define PIN_LIDAR_SCL A5  /* TWI SCL, LIDAR-Lite v3 green wire */
/* PAIR jumper: D4 to GND, read once at boot (internal pull-up, so an open
 * pin reads "no jumper"). In: the pairing window opens (sign.h). The UART
 * cannot tell USB from the XBee (both drive D0), so this pin, which needs a
 * hand on the board, is what keeps key setting off the radio. */
#define PIN_PAIR_JUMPER 4
#define PIN_STATUS_LED 13 /* on-board LED: toggles with every HEALTH (1 Hz) = loop alive */

#endif /* PINS_H */
