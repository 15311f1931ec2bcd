/* simnano.h: the simulated Arduino Nano: its parts and the commands that drive them.
 *
 * One `sim_t` holds the AVR (simavr, ATmega328P at 16 MHz running firmware.elf), the LIDAR-Lite v3
 * model on its TWI bus, the UART-to-pty bridge, the true-distance track, the profile's timed
 * commands, and the pacing. control.c reads commands (from the profile or the control channel) and
 * applies them; main.c runs the loop.
 */
#ifndef SIMNANO_H
#define SIMNANO_H

#include <stdint.h>
#include <stdio.h>
#include "sim_avr.h"
#include "lidar.h"
#include "serial_bridge.h"
#include "truth.h"

#define SIM_FREQUENCY 16000000u
#define SIM_MAX_EVENTS 4096
#define SIM_LINE 256

typedef struct sim_event_t {
	double t;
	char line[SIM_LINE];
} sim_event_t;

typedef struct sim_t {
	avr_t *avr;
	lidar_t lidar;
	bridge_t bridge;
	truth_t truth;

	sim_event_t event[SIM_MAX_EVENTS];
	int n_events, next_event;

	double speed;		/* simulated seconds per wall second; 0: as fast as possible */
	int paused;
	double run_until;	/* pause when simulated time reaches it (< 0: never) */
	double quit_at;		/* quit when simulated time reaches it (< 0: never) */
	double report_interval, next_report;
	/* Real-time pacing (speed > 0): the most wall time the simulation was ever behind its
	 * schedule, and how often it fell so far behind (0.5 s) that it started counting again. A
	 * machine short of CPU shows here first: the firmware's clock then lags the world's. */
	double behind_max;
	unsigned long resyncs;
	int quit;
	int exit_code;
	int pending_reset;	/* set by the reset hook: report the cause once the reset is done */

	const char *eeprom_path;
	uint8_t eeprom_saved[1024];
	int eeprom_size;
	uint64_t boots;
} sim_t;

double sim_time(sim_t *s);
/* Applies one command line; `from_profile` is the profile file's name and line (NULL: control
 * channel). Returns 0, or -1 after printing "error: ..." on stdout. */
int sim_command(sim_t *s, const char *line, const char *origin);
/* Loads a profile file: distance keypoints into the truth track, the rest as timed commands. */
int sim_load_profile(sim_t *s, const char *path);
void sim_reset_avr(sim_t *s, uint8_t mcusr_flags, const char *cause);
void sim_save_eeprom(sim_t *s);

#endif
