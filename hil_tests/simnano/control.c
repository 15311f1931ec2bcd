/* control.c: the command language shared by profile files and the control channel (stdin).
 *
 * One command a line; the reference is docs/hil.md. Every command answers one line on stdout:
 * "ok <command>" (queries print their answer line first), or "error: <why>".
 */
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "simnano.h"

#define MAX_ARGS 8

/* MCUSR bits of the ATmega328P */
#define MCUSR_PORF (1 << 0)
#define MCUSR_EXTRF (1 << 1)

static int split(char *line, char **argv)
{
	int argc = 0;
	for (char *p = strtok(line, " \t\r\n"); p && argc < MAX_ARGS; p = strtok(NULL, " \t\r\n"))
		argv[argc++] = p;
	return argc;
}

static int number(const char *text, double lo, double hi, double *out)
{
	char *end;
	errno = 0;
	double v = strtod(text, &end);
	if (errno || end == text || *end || !isfinite(v) || v < lo || v > hi)
		return -1;
	*out = v;
	return 0;
}

static int fail(const char *origin, const char *fmt, const char *a, const char *b)
{
	printf("error: %s%s", origin ? origin : "", origin ? ": " : "");
	printf(fmt, a, b);
	printf("\n");
	return -1;
}

/* One command being run: the sim (NULL: only check the shape, while a profile loads), the words,
 * where the line came from (for messages), and whether it is a profile's timed command. */
typedef struct cmd_ctx_t {
	sim_t *s;
	int argc;
	char **argv;
	const char *origin;
	int in_profile;
} cmd_ctx_t;

/* argv[i] as a number in [lo, hi]; prints the error and returns -1 otherwise. */
static int arg_number(const cmd_ctx_t *c, int i, double lo, double hi, double *out, const char *what)
{
	if (number(c->argv[i], lo, hi, out) < 0)
		return fail(c->origin, "%s: not a number in range: %s", what, c->argv[i]);
	return 0;
}

static int cmd_distance(cmd_ctx_t *c)
{
	double cm;
	if (arg_number(c, 1, 0, 100000, &cm, "distance") < 0)
		return -1;
	if (c->s) {
		double now = sim_time(c->s);
		c->s->truth.live = 0;
		truth_cut(&c->s->truth, now);
		truth_add_key(&c->s->truth, now, cm);
	}
	return 0;
}

static int cmd_ramp(cmd_ctx_t *c)
{
	double cm, seconds;
	if (c->in_profile)
		return fail(c->origin, "%s: use distance keypoints in a profile%s", c->argv[0], "");
	if (arg_number(c, 1, 0, 100000, &cm, "distance") < 0 || arg_number(c, 2, 0, 1e6, &seconds, "duration") < 0)
		return -1;
	if (c->s) {
		double now = sim_time(c->s);
		c->s->truth.live = 0;
		truth_cut(&c->s->truth, now);
		truth_add_key(&c->s->truth, now + seconds, cm);
	}
	return 0;
}

static int cmd_noise(cmd_ctx_t *c)
{
	double sigma;
	if (arg_number(c, 1, 0, 1000, &sigma, "noise") < 0)
		return -1;
	if (c->s)
		c->s->lidar.noise_sigma_cm = sigma;
	return 0;
}

static int cmd_outliers(cmd_ctx_t *c)
{
	double p, cm;
	if (arg_number(c, 1, 0, 1, &p, "probability") < 0 || arg_number(c, 2, 0, 10000, &cm, "amplitude") < 0)
		return -1;
	if (c->s) {
		c->s->lidar.outlier_prob = p;
		c->s->lidar.outlier_cm = cm;
	}
	return 0;
}

/* fault NAME on|off, or fault clear */
static int cmd_fault(cmd_ctx_t *c)
{
	if (c->argc == 2 && !strcmp(c->argv[1], "clear")) {
		if (c->s)
			c->s->lidar.faults = 0;
		return 0;
	}
	if (c->argc != 3 || (strcmp(c->argv[2], "on") && strcmp(c->argv[2], "off")))
		return fail(c->origin, "usage: fault NAME on|off, or fault clear (names: %s)%s", lidar_fault_names(), "");
	unsigned bit = lidar_fault_by_name(c->argv[1]);
	if (!bit)
		return fail(c->origin, "unknown fault %s (names: %s)", c->argv[1], lidar_fault_names());
	if (c->s)
		lidar_set_fault(&c->s->lidar, bit, !strcmp(c->argv[2], "on"));
	return 0;
}

/* lidar reset|power, or lidar set REGISTER VALUE */
static int cmd_lidar(cmd_ctx_t *c)
{
	if (c->argc == 4 && !strcmp(c->argv[1], "set")) {
		/* the sensor's register changes under the driver (a glitch): the driver should notice */
		double reg, value;
		if (arg_number(c, 2, 0, 255, &reg, "register") < 0 || arg_number(c, 3, 0, 255, &value, "value") < 0)
			return -1;
		if (c->s)
			c->s->lidar.reg[(uint8_t)reg] = (uint8_t)value;
		return 0;
	}
	if (c->argc != 2 || (strcmp(c->argv[1], "reset") && strcmp(c->argv[1], "power")))
		return fail(c->origin, "usage: lidar reset|power, or lidar set REGISTER VALUE%s%s", "", "");
	if (c->s) {
		if (!strcmp(c->argv[1], "reset"))
			c->s->lidar.stats.resets++;
		lidar_power_on(&c->s->lidar);
	}
	return 0;
}

static int cmd_reset(cmd_ctx_t *c)
{
	if (c->s)
		sim_reset_avr(c->s, MCUSR_EXTRF, "external");
	return 0;
}

static int cmd_power(cmd_ctx_t *c)
{
	sim_t *s = c->s;
	if (s) {
		/* the whole board loses power: SRAM forgets, the sensor restarts too */
		for (uint32_t i = s->avr->ioend + 1; i <= s->avr->ramend; i++)
			s->avr->data[i] = 0;
		lidar_power_on(&s->lidar);
		sim_reset_avr(s, MCUSR_PORF, "power_on");
	}
	return 0;
}

static int cmd_hang(cmd_ctx_t *c)
{
	sim_t *s = c->s;
	if (s) {
		/* a lockup with interrupts off: only the watchdog gets the AVR out of this loop */
		avr_t *avr = s->avr;
		uint32_t at = (avr->flashend - 3) & ~1u;
		avr->flash[at] = 0xff;	/* rjmp .-2 (0xcfff) */
		avr->flash[at + 1] = 0xcf;
		avr->pc = at;
		avr->sreg[S_I] = 0;
		printf("event hang t=%.6f\n", sim_time(s));
	}
	return 0;
}

static int cmd_ber(cmd_ctx_t *c)
{
	double rate;
	if (arg_number(c, 1, 0, 0.5, &rate, "bit error rate") < 0)
		return -1;
	if (c->s)
		c->s->bridge.impair.ber = rate;
	return 0;
}

static int cmd_drop(cmd_ctx_t *c)
{
	double p;
	if (arg_number(c, 1, 0, 1, &p, "drop probability") < 0)
		return -1;
	if (c->s)
		c->s->bridge.impair.drop = p;
	return 0;
}

static int cmd_burst(cmd_ctx_t *c)
{
	double p, len;
	if (arg_number(c, 1, 0, 1, &p, "burst probability") < 0 || arg_number(c, 2, 1, 1000, &len, "burst length") < 0)
		return -1;
	if (c->s) {
		c->s->bridge.impair.burst = p;
		c->s->bridge.impair.burst_len = (int)len;
	}
	return 0;
}

static int cmd_latency(cmd_ctx_t *c)
{
	double ms;
	if (arg_number(c, 1, 0, 10000, &ms, "latency") < 0)
		return -1;
	if (c->s)
		c->s->bridge.latency_cycles = (uint64_t)(ms * 1e-3 * c->s->avr->frequency);
	return 0;
}

static int cmd_unplug(cmd_ctx_t *c)
{
	if (c->s) {
		bridge_unplug(&c->s->bridge);
		printf("event unplugged t=%.6f\n", sim_time(c->s));
	}
	return 0;
}

static int cmd_replug(cmd_ctx_t *c)
{
	if (c->s) {
		if (bridge_plug(&c->s->bridge) < 0)
			return fail(c->origin, "cannot open a pty: %s%s", strerror(errno), "");
		printf("event plugged pty=%s t=%.6f\n", c->s->bridge.slave_name, sim_time(c->s));
	}
	return 0;
}

static int cmd_pause(cmd_ctx_t *c)
{
	if (c->s)
		c->s->paused = 1;
	return 0;
}

static int cmd_resume(cmd_ctx_t *c)
{
	if (c->s) {
		c->s->paused = 0;
		c->s->run_until = -1;
	}
	return 0;
}

static int cmd_run(cmd_ctx_t *c)
{
	double seconds;
	if (arg_number(c, 1, 0, 1e7, &seconds, "duration") < 0)
		return -1;
	if (c->s) {
		c->s->paused = 0;
		c->s->run_until = sim_time(c->s) + seconds;
	}
	return 0;
}

static int cmd_speed(cmd_ctx_t *c)
{
	double factor;
	if (arg_number(c, 1, 0, 1000, &factor, "speed") < 0)
		return -1;
	if (c->s)
		c->s->speed = factor;
	return 0;
}

static int cmd_time(cmd_ctx_t *c)
{
	if (c->s)
		printf("time t=%.6f\n", sim_time(c->s));
	return 0;
}

static int cmd_stats(cmd_ctx_t *c)
{
	sim_t *s = c->s;
	if (s) {
		printf("sim t=%.6f boots=%llu cycles=%llu true_cm=%.2f\n", sim_time(s),
			(unsigned long long)s->boots, (unsigned long long)s->avr->cycle, truth_at(&s->truth, sim_time(s)));
		lidar_print_stats(&s->lidar, stdout);
		bridge_print_stats(&s->bridge, stdout);
		printf("pacing behind_max=%.6f resyncs=%lu\n", s->behind_max, s->resyncs);
	}
	return 0;
}

static int cmd_regs(cmd_ctx_t *c)
{
	if (c->s)
		lidar_print_regs(&c->s->lidar, stdout);
	return 0;
}

static int cmd_quit(cmd_ctx_t *c)
{
	if (c->s)
		c->s->quit = 1;
	return 0;
}

/* The command language (docs/hil.md), one row a command. `args`: the number of words after the
 * name, or ARGS_ANY when the handler checks them itself (its usage line is then its own). */
#define ARGS_ANY (-1)
typedef struct cmd_t {
	const char *name;
	int args;
	const char *usage;
	int (*handler)(cmd_ctx_t *c);
} cmd_t;

static const cmd_t commands[] = {
	/* the true distance and the sensor */
	{"distance", 1, "distance CM", cmd_distance},
	{"ramp", 2, "ramp CM SECONDS", cmd_ramp},
	{"noise", 1, "noise SIGMA_CM", cmd_noise},
	{"outliers", 2, "outliers PROBABILITY CM", cmd_outliers},
	{"fault", ARGS_ANY, NULL, cmd_fault},
	{"lidar", ARGS_ANY, NULL, cmd_lidar},
	/* the board */
	{"reset", 0, "reset", cmd_reset},
	{"power", 0, "power", cmd_power},
	{"hang", 0, "hang", cmd_hang},
	/* the radio link */
	{"ber", 1, "ber RATE", cmd_ber},
	{"drop", 1, "drop PROBABILITY", cmd_drop},
	{"burst", 2, "burst PROBABILITY LENGTH", cmd_burst},
	{"latency", 1, "latency MS", cmd_latency},
	{"unplug", 0, "unplug", cmd_unplug},
	{"replug", 0, "replug", cmd_replug},
	/* time */
	{"pause", 0, "pause", cmd_pause},
	{"resume", 0, "resume", cmd_resume},
	{"run", 1, "run SECONDS", cmd_run},
	{"speed", 1, "speed FACTOR (0: as fast as possible)", cmd_speed},
	/* queries and the end */
	{"time", 0, "time", cmd_time},
	{"stats", 0, "stats", cmd_stats},
	{"regs", 0, "regs", cmd_regs},
	{"quit", 0, "quit", cmd_quit},
	{"end", 0, "end", cmd_quit},
};

static const cmd_t *find_command(const char *name)
{
	for (size_t i = 0; i < sizeof(commands) / sizeof(commands[0]); i++)
		if (!strcmp(commands[i].name, name))
			return &commands[i];
	return NULL;
}

/* Checks a command's shape; with s == NULL nothing is applied (profile loading). */
static int run(sim_t *s, char *line, const char *origin, int in_profile)
{
	char copy[SIM_LINE];
	snprintf(copy, sizeof(copy), "%s", line);
	char *argv[MAX_ARGS];
	int argc = split(copy, argv);
	if (argc == 0)
		return 0;
	const cmd_t *cmd = find_command(argv[0]);
	if (!cmd)
		return fail(origin, "unknown command %s (see docs/hil.md)%s", argv[0], "");
	if (cmd->args != ARGS_ANY && argc != cmd->args + 1)
		return fail(origin, "usage: %s%s", cmd->usage, "");
	cmd_ctx_t ctx = {.s = s, .argc = argc, .argv = argv, .origin = origin, .in_profile = in_profile};
	if (cmd->handler(&ctx) < 0)
		return -1;
	if (s && !in_profile)
		printf("ok %s\n", cmd->name);
	else if (s && in_profile)
		printf("profile t=%.6f %s\n", sim_time(s), line);
	return 0;
}

int sim_command(sim_t *s, const char *line, const char *origin)
{
	if (s && s->bridge.uart_log)
		fflush(s->bridge.uart_log);	/* whoever sent the command sees the log up to now */
	char buf[SIM_LINE];
	snprintf(buf, sizeof(buf), "%s", line);
	return run(s, buf, origin, origin != NULL);
}

int sim_load_profile(sim_t *s, const char *path)
{
	FILE *f = fopen(path, "r");
	if (!f) {
		printf("error: profile %s: %s\n", path, strerror(errno));
		return -1;
	}
	char line[SIM_LINE + 64];
	char origin[600];
	int lineno = 0;
	double last_t = 0, last_key_t = -1;
	while (fgets(line, sizeof(line), f)) {
		lineno++;
		snprintf(origin, sizeof(origin), "%s:%d", path, lineno);
		char *hash = strchr(line, '#');
		if (hash)
			*hash = 0;
		char *p = line;
		while (isspace((unsigned char)*p))
			p++;
		char *end = p + strlen(p);
		while (end > p && isspace((unsigned char)end[-1]))
			*--end = 0;
		if (!*p)
			continue;
		if (strlen(p) >= SIM_LINE) {
			printf("error: %s: line too long\n", origin);
			fclose(f);
			return -1;
		}
		double t = 0;
		if (isdigit((unsigned char)*p) || *p == '+' || *p == '.') {
			int relative = *p == '+';
			char *num_end;
			errno = 0;
			double v = strtod(p + relative, &num_end);
			if (errno || num_end == p + relative || !isspace((unsigned char)*num_end) || v < 0) {
				printf("error: %s: expected a time in seconds, then a command\n", origin);
				fclose(f);
				return -1;
			}
			t = relative ? last_t + v : v;
			if (t < last_t) {
				printf("error: %s: time %.6f goes backwards (previous line: %.6f)\n", origin, t, last_t);
				fclose(f);
				return -1;
			}
			p = num_end;
			while (isspace((unsigned char)*p))
				p++;
		} else {
			t = last_t;
		}
		last_t = t;
		if (!strncmp(p, "distance", 8) && isspace((unsigned char)p[8])) {
			double cm;
			if (number(p + 9 + strspn(p + 9, " \t"), 0, 100000, &cm) < 0) {
				printf("error: %s: usage: T distance CM\n", origin);
				fclose(f);
				return -1;
			}
			if (t < last_key_t) {
				printf("error: %s: distance keypoints must come in time order\n", origin);
				fclose(f);
				return -1;
			}
			last_key_t = t;
			if (truth_add_key(&s->truth, t, cm) < 0) {
				printf("error: %s: too many distance keypoints (at most %d)\n", origin, TRUTH_MAX_KEYS);
				fclose(f);
				return -1;
			}
			continue;
		}
		if (run(NULL, p, origin, 1) < 0) {
			fclose(f);
			return -1;
		}
		if (s->n_events >= SIM_MAX_EVENTS) {
			printf("error: %s: too many timed commands (at most %d)\n", origin, SIM_MAX_EVENTS);
			fclose(f);
			return -1;
		}
		s->event[s->n_events].t = t;
		snprintf(s->event[s->n_events].line, SIM_LINE, "%s", p);
		s->n_events++;
	}
	fclose(f);
	return 0;
}
