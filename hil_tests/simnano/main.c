/* simnano: the real firmware.elf on a simulated ATmega328P (simavr, 16 MHz) with a LIDAR-Lite v3 on
 * its TWI bus and its UART on a pseudo-terminal. Usage and the command language: docs/hil.md. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <libgen.h>
#include <limits.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>
#include "simnano.h"
#include "sim_elf.h"
#include "sim_io.h"
#include "avr_eeprom.h"
#include "avr_watchdog.h"
#include "avr_ioport.h"

#define MCUSR_ADDR 0x54	/* data-space address of MCUSR on the ATmega328P */
#define MCUSR_WDRF (1 << 3)
#define CHUNK_S 0.0005	/* the loop looks at its inputs every 0.5 ms of simulated time */

static volatile sig_atomic_t stop_signal;
static sim_t sim;	/* large (queues, events): static rather than on the stack */

static void on_signal(int sig)
{
	stop_signal = sig;
}

double sim_time(sim_t *s)
{
	return (double)s->avr->cycle / s->avr->frequency;
}

static double wall_now(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* simavr's own messages go to stderr so that stdout stays a clean line protocol */
static void logger(avr_t *avr, const int level, const char *format, va_list ap)
{
	(void)avr;
	if (level > LOG_WARNING)
		return;
	fprintf(stderr, "simavr: ");
	vfprintf(stderr, format, ap);
}

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
	(void)avr;
	(void)how_long;
}

static avr_eeprom_desc_t eeprom_memory(sim_t *s)
{
	avr_eeprom_desc_t d = {.ee = NULL, .offset = 0, .size = (uint32_t)s->eeprom_size};
	avr_ioctl(s->avr, AVR_IOCTL_EEPROM_GET, &d);
	return d;
}

void sim_save_eeprom(sim_t *s)
{
	if (!s->eeprom_path)
		return;
	avr_eeprom_desc_t d = eeprom_memory(s);
	if (!d.ee || !memcmp(d.ee, s->eeprom_saved, s->eeprom_size))
		return;
	char tmp[PATH_MAX];
	snprintf(tmp, sizeof(tmp), "%s.tmp", s->eeprom_path);
	FILE *f = fopen(tmp, "wb");
	if (!f || fwrite(d.ee, 1, s->eeprom_size, f) != (size_t)s->eeprom_size || fclose(f) != 0) {
		printf("error: cannot write the EEPROM file %s: %s\n", tmp, strerror(errno));
		return;
	}
	if (rename(tmp, s->eeprom_path) < 0) {
		printf("error: cannot write the EEPROM file %s: %s\n", s->eeprom_path, strerror(errno));
		return;
	}
	memcpy(s->eeprom_saved, d.ee, s->eeprom_size);
}

static int load_eeprom(sim_t *s)
{
	avr_eeprom_desc_t d = eeprom_memory(s);
	if (!d.ee)
		return -1;
	memcpy(s->eeprom_saved, d.ee, s->eeprom_size);
	if (!s->eeprom_path)
		return 0;
	FILE *f = fopen(s->eeprom_path, "rb");
	if (!f) {
		if (errno == ENOENT)
			return 0;	/* a fresh board: erased EEPROM, the file comes at the first save */
		printf("error: EEPROM file %s: %s\n", s->eeprom_path, strerror(errno));
		return -1;
	}
	uint8_t buf[1024 + 1];
	size_t n = fread(buf, 1, sizeof(buf), f);
	fclose(f);
	if (n != (size_t)s->eeprom_size) {
		printf("error: EEPROM file %s: %zu bytes, expected %d\n", s->eeprom_path, n, s->eeprom_size);
		return -1;
	}
	memcpy(d.ee, buf, n);
	memcpy(s->eeprom_saved, buf, n);
	return 0;
}

/* An avr_io_t of our own only to hear about every reset, the watchdog's included. */
static avr_watchdog_t *find_watchdog(avr_t *avr)
{
	for (avr_io_t *io = avr->io_port; io; io = io->next)
		if (io->kind && !strcmp(io->kind, "watchdog"))
			return (avr_watchdog_t *)io;
	return NULL;
}

static void on_reset(avr_io_t *io)
{
	(void)io;
	sim.pending_reset = 1;
	lidar_bus_reset(&sim.lidar);
	bridge_avr_reset(&sim.bridge);
}

static avr_io_t reset_watch = {.kind = "simnano-reset", .reset = on_reset};

void sim_reset_avr(sim_t *s, uint8_t mcusr_flags, const char *cause)
{
	avr_reset(s->avr);
	s->avr->data[MCUSR_ADDR] |= mcusr_flags;
	s->pending_reset = 0;
	s->boots++;
	sim_save_eeprom(s);
	printf("event reset cause=%s t=%.6f\n", cause, sim_time(s));
}

/* A reset the AVR did to itself (the watchdog): name it from MCUSR after the fact. */
static void report_self_reset(sim_t *s)
{
	avr_watchdog_t *wd = find_watchdog(s->avr);
	int watchdog = (s->avr->data[MCUSR_ADDR] & MCUSR_WDRF) || (wd && wd->reset_context.wdrf);
	s->pending_reset = 0;
	s->boots++;
	sim_save_eeprom(s);
	printf("event reset cause=%s t=%.6f\n", watchdog ? "watchdog" : "other", sim_time(s));
}

static void usage(FILE *out)
{
	fprintf(out,
		"usage: simnano [options] [FIRMWARE.elf]\n"
		"  The firmware on a simulated Nano (ATmega328P, 16 MHz) with a LIDAR-Lite v3 on I2C 0x62 and\n"
		"  its UART (the XBee) on a pseudo-terminal. Commands on stdin; see docs/hil.md.\n"
		"options:\n"
		"  --pty PATH           make a symlink to the pty at PATH (default: print the pty's name only)\n"
		"  --profile FILE       scripted true distance, noise, faults and commands over time\n"
		"  --live-udp PORT      true distance from UDP datagrams on 127.0.0.1:PORT (ASCII cm)\n"
		"  --fast               as fast as possible (default: real time)\n"
		"  --speed X            real time times X (default 1)\n"
		"  --until SECONDS      quit at this simulated time\n"
		"  --paused             start paused (then `run SECONDS` or `resume`)\n"
		"  --eeprom FILE        EEPROM contents, loaded at start and saved on change\n"
		"  --seed N             random seed for noise and impairments (default 1)\n"
		"  --noise SIGMA        sensor noise in cm (default 1.0)\n"
		"  --ber X --drop X --burst P:LEN --latency MS   link impairments and radio latency\n"
		"  --report S           print the simulated time every S simulated seconds (default 0.1; 0 off)\n"
		"  --uart-log FILE      log every UART byte with its simulated time\n"
		"  --no-stdin           no control channel (stdin is not read, its end does not quit)\n"
		"  --pair-jumper        the PAIR jumper is in (D4 to GND): the firmware opens its pairing window\n");
}

static int parse_burst(const char *text, double *p, int *len)
{
	char *colon;
	*p = strtod(text, &colon);
	if (*colon != ':')
		return -1;
	*len = atoi(colon + 1);
	return (*p < 0 || *p > 1 || *len < 1) ? -1 : 0;
}

static void default_elf(char *out, size_t n)
{
	char exe[PATH_MAX];
	ssize_t len = readlink("/proc/self/exe", exe, sizeof(exe) - 1);
	if (len < 0) {
		snprintf(out, n, "firmware/arduino_nano/build/firmware.elf");
		return;
	}
	exe[len] = 0;
	/* hil_tests/build/simnano -> firmware/arduino_nano/build/firmware.elf */
	snprintf(out, n, "%s/../../firmware/arduino_nano/build/firmware.elf", dirname(exe));
}

static void read_live_udp(sim_t *s, int fd)
{
	char buf[64];
	for (;;) {
		ssize_t n = recv(fd, buf, sizeof(buf) - 1, 0);
		if (n <= 0)
			return;
		buf[n] = 0;
		char *end;
		double cm = strtod(buf, &end);
		while (*end == ' ' || *end == '\n' || *end == '\r')
			end++;
		if (end == buf || *end || !(cm >= 0 && cm <= 100000)) {
			fprintf(stderr, "simnano: ignoring a live datagram that is not a distance in cm\n");
			continue;
		}
		s->truth.live = 1;
		s->truth.live_cm = cm;
	}
}

static char stdin_buf[4096];
static size_t stdin_len;

/* Returns -1 at the end of stdin. */
static int read_stdin(sim_t *s)
{
	for (;;) {
		ssize_t n = read(0, stdin_buf + stdin_len, sizeof(stdin_buf) - 1 - stdin_len);
		if (n == 0)
			return -1;
		if (n < 0)
			return 0;
		stdin_len += (size_t)n;
		char *nl;
		while ((nl = memchr(stdin_buf, '\n', stdin_len))) {
			*nl = 0;
			sim_command(s, stdin_buf, NULL);
			size_t used = (size_t)(nl - stdin_buf) + 1;
			memmove(stdin_buf, stdin_buf + used, stdin_len - used);
			stdin_len -= used;
		}
		if (stdin_len >= sizeof(stdin_buf) - 1) {
			printf("error: command line too long\n");
			stdin_len = 0;
		}
	}
}

/* The command line, as given. */
typedef struct options_t {
	const char *pty_path, *profile, *uart_log;
	int live_port, use_stdin, start_paused, burst_len, pair_jumper;
	double speed, until, noise, ber, drop, burst, latency_ms, report;
	uint64_t seed;
	char elf_path[PATH_MAX];
} options_t;

/* Returns -1 to go on, else the exit status (0 after --help, 2 for a bad option). */
static int parse_options(int argc, char **argv, options_t *o)
{
	static const struct option opts[] = {
		{"pty", required_argument, 0, 'p'}, {"profile", required_argument, 0, 'P'},
		{"live-udp", required_argument, 0, 'u'}, {"fast", no_argument, 0, 'f'},
		{"speed", required_argument, 0, 's'}, {"until", required_argument, 0, 'U'},
		{"paused", no_argument, 0, 'z'}, {"eeprom", required_argument, 0, 'e'},
		{"seed", required_argument, 0, 'S'}, {"noise", required_argument, 0, 'n'},
		{"ber", required_argument, 0, 'b'}, {"drop", required_argument, 0, 'd'},
		{"burst", required_argument, 0, 'B'}, {"latency", required_argument, 0, 'l'},
		{"report", required_argument, 0, 'r'}, {"uart-log", required_argument, 0, 'L'},
		{"no-stdin", no_argument, 0, 'N'}, {"pair-jumper", no_argument, 0, 'J'},
		{"help", no_argument, 0, 'h'}, {0, 0, 0, 0},
	};
	*o = (options_t){.use_stdin = 1, .speed = 1.0, .until = -1, .noise = 1.0, .report = 0.1, .seed = 1};
	for (int c; (c = getopt_long(argc, argv, "h", opts, NULL)) != -1;) {
		switch (c) {
		case 'p': o->pty_path = optarg; break;
		case 'P': o->profile = optarg; break;
		case 'u': o->live_port = atoi(optarg); break;
		case 'f': o->speed = 0; break;
		case 's': o->speed = atof(optarg); break;
		case 'U': o->until = atof(optarg); break;
		case 'z': o->start_paused = 1; break;
		case 'e': sim.eeprom_path = optarg; break;
		case 'S': o->seed = strtoull(optarg, NULL, 0); break;
		case 'n': o->noise = atof(optarg); break;
		case 'b': o->ber = atof(optarg); break;
		case 'd': o->drop = atof(optarg); break;
		case 'B':
			if (parse_burst(optarg, &o->burst, &o->burst_len) < 0) {
				fprintf(stderr, "simnano: --burst: expected PROBABILITY:LENGTH, got %s\n", optarg);
				return 2;
			}
			break;
		case 'l': o->latency_ms = atof(optarg); break;
		case 'r': o->report = atof(optarg); break;
		case 'L': o->uart_log = optarg; break;
		case 'N': o->use_stdin = 0; break;
		case 'J': o->pair_jumper = 1; break;
		case 'h': usage(stdout); return 0;
		default: usage(stderr); return 2;
		}
	}
	if (o->live_port < 0 || o->live_port > 65535 || o->speed < 0 || o->noise < 0 || o->ber < 0 || o->ber > 0.5 ||
		o->drop < 0 || o->drop > 1 || o->latency_ms < 0 || o->report < 0) {
		fprintf(stderr, "simnano: an option is out of range (see --help)\n");
		return 2;
	}
	if (optind < argc)
		snprintf(o->elf_path, sizeof(o->elf_path), "%s", argv[optind]);
	else
		default_elf(o->elf_path, sizeof(o->elf_path));
	return -1;
}

/* The ATmega328P at 16 MHz with the firmware loaded; 0, or -1 after saying why on stderr. */
static int make_avr(const char *elf_path)
{
	if (access(elf_path, R_OK) < 0) {
		fprintf(stderr, "simnano: cannot read the firmware %s: %s (build it: make -C firmware/arduino_nano)\n",
			elf_path, strerror(errno));
		return -1;
	}
	avr_global_logger_set(logger);
	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(elf_path, &fw) < 0) {
		fprintf(stderr, "simnano: %s is not an AVR ELF file simavr can load\n", elf_path);
		return -1;
	}
	/* an Arduino build carries no .mmcu section: the Nano's chip and crystal */
	snprintf(fw.mmcu, sizeof(fw.mmcu), "atmega328p");
	fw.frequency = SIM_FREQUENCY;
	sim.avr = avr_make_mcu_by_name(fw.mmcu);
	if (!sim.avr) {
		fprintf(stderr, "simnano: this simavr has no atmega328p core\n");
		return -1;
	}
	avr_init(sim.avr);
	avr_load_firmware(sim.avr, &fw);
	sim.avr->frequency = SIM_FREQUENCY;
	sim.avr->log = LOG_WARNING;
	/* the loop paces the simulation itself; simavr's sleep callback would usleep() in real time */
	sim.avr->sleep = no_sleep;
	sim.eeprom_size = 1024;
	sim.avr->data[MCUSR_ADDR] |= 1;	/* PORF: this simavr leaves it to the board */
	avr_register_io(sim.avr, &reset_watch);
	return 0;
}

/* The board around the AVR: the true distance, the sensor, the UART bridge, the EEPROM file and
 * the profile; 0, or -1 after saying why. */
static int make_board(const options_t *o)
{
	truth_init(&sim.truth);
	if (lidar_init(&sim.lidar, sim.avr, &sim.truth, o->seed) < 0 ||
		bridge_init(&sim.bridge, sim.avr, o->pty_path, o->seed) < 0) {
		fprintf(stderr, "simnano: the atmega328p core lacks its TWI or UART\n");
		return -1;
	}
	sim.lidar.noise_sigma_cm = o->noise;
	if (o->pair_jumper) {
		/* the PAIR jumper (firmware pins.h: D4 = PD4 to GND): an external driver, so simavr reads
		   the pin low even with the firmware's pull-up on */
		avr_ioport_external_t jumper = {.name = 'D', .mask = 1 << 4, .value = 0};
		avr_ioctl(sim.avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &jumper);
		avr_raise_irq(avr_io_getirq(sim.avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 4), 0);
	}
	sim.bridge.impair = (bridge_impair_t){.ber = o->ber, .drop = o->drop, .burst = o->burst,
		.burst_len = o->burst_len};
	sim.bridge.latency_cycles = (uint64_t)(o->latency_ms * 1e-3 * SIM_FREQUENCY);
	if (o->uart_log) {
		sim.bridge.uart_log = fopen(o->uart_log, "w");
		if (!sim.bridge.uart_log) {
			fprintf(stderr, "simnano: --uart-log %s: %s\n", o->uart_log, strerror(errno));
			return -1;
		}
		sim.lidar.log = sim.bridge.uart_log;
	}
	if (load_eeprom(&sim) < 0)
		return -1;
	if (o->profile && sim_load_profile(&sim, o->profile) < 0)
		return -1;
	return 0;
}

/* A non-blocking UDP socket on 127.0.0.1:port for --live-udp; -1 after saying why. */
static int open_live_udp(int port)
{
	int udp = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
	struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port),
		.sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
	if (udp < 0 || bind(udp, (struct sockaddr *)&a, sizeof(a)) < 0) {
		fprintf(stderr, "simnano: --live-udp %d: %s\n", port, strerror(errno));
		if (udp >= 0)
			close(udp);
		return -1;
	}
	return udp;
}

/* What is due at simulated time `now`: the end of a `run`, the profile's commands, a time report. */
static void do_timed(double now)
{
	if (sim.run_until >= 0 && now >= sim.run_until) {
		sim.run_until = -1;
		sim.paused = 1;
		printf("paused t=%.6f\n", now);
	}
	while (sim.next_event < sim.n_events && sim.event[sim.next_event].t <= now) {
		sim_command(&sim, sim.event[sim.next_event].line, "profile");
		sim.next_event++;
	}
	if (sim.report_interval > 0 && now >= sim.next_report) {
		printf("t %.6f\n", now);
		while (sim.next_report <= now)
			sim.next_report += sim.report_interval;
	}
}

/* Runs the AVR for one chunk, cut short at the next timed command or stop so those happen on time. */
static void run_chunk(uint64_t chunk, int *halted)
{
	uint64_t target = sim.avr->cycle + chunk;
	double limits[3] = {sim.next_event < sim.n_events ? sim.event[sim.next_event].t : -1, sim.run_until,
		sim.quit_at};
	for (int i = 0; i < 3; i++)
		if (limits[i] >= 0) {
			uint64_t c = (uint64_t)(limits[i] * SIM_FREQUENCY + 0.5);
			if (c > sim.avr->cycle && c < target)
				target = c;
		}
	while (sim.avr->cycle < target) {
		int state = avr_run(sim.avr);
		if (sim.pending_reset)
			report_self_reset(&sim);
		if (state == cpu_Done || state == cpu_Crashed) {
			if (!*halted)
				printf("event %s t=%.6f\n", state == cpu_Done ? "halted" : "crashed", sim_time(&sim));
			*halted = 1;
			/* time goes on for the board (the sensor, the link); the CPU waits for a reset */
			sim.avr->cycle = target;
		} else {
			*halted = 0;
		}
	}
}

/* Real-time pacing: where simulated and wall time were last lined up. */
typedef struct pacer_t {
	double wall0, sim0, last_speed;
	int was_paused;
} pacer_t;

/* Wall seconds to wait before the next chunk (0: go on at once). */
static double pacing_wait(pacer_t *p, int blocked)
{
	if (sim.paused != p->was_paused || sim.speed != p->last_speed) {
		p->wall0 = wall_now();
		p->sim0 = sim_time(&sim);
		p->was_paused = sim.paused;
		p->last_speed = sim.speed;
	}
	if (sim.paused) {
		if (sim.bridge.uart_log)
			fflush(sim.bridge.uart_log);	/* a paused run's log is complete for its reader */
		return 0.02;
	}
	if (blocked && sim.speed == 0)
		return 0.01;	/* as fast as the reader takes the bytes, like a flow-controlled port */
	if (sim.speed <= 0)
		return 0;
	double wait = p->wall0 + (sim_time(&sim) - p->sim0) / sim.speed - wall_now();
	if (-wait > sim.behind_max)
		sim.behind_max = -wait;
	if (wait < -0.5) {
		/* too far behind real time to catch up: start counting again from here */
		p->wall0 = wall_now();
		p->sim0 = sim_time(&sim);
		sim.resyncs++;
		return 0;
	}
	return wait;
}

/* Sleeps up to `wait` seconds, waking early for input on stdin, the UDP socket or the pty. */
static void wait_for_input(double wait, int use_stdin, int udp, int blocked)
{
	struct pollfd p[3];
	int n = 0;
	if (use_stdin)
		p[n++] = (struct pollfd){.fd = 0, .events = POLLIN};
	if (udp >= 0)
		p[n++] = (struct pollfd){.fd = udp, .events = POLLIN};
	/* with no client the master reports POLLHUP at once and for good: polling it then would
	 * return immediately and let the simulation run ahead of real time; a new client is noticed
	 * by the next bridge_service, one chunk later */
	if (bridge_fd(&sim.bridge) >= 0 && sim.bridge.client)
		p[n++] = (struct pollfd){.fd = bridge_fd(&sim.bridge), .events = blocked ? POLLOUT : POLLIN};
	struct timespec ts = {.tv_sec = (time_t)wait, .tv_nsec = (long)((wait - (time_t)wait) * 1e9)};
	ppoll(p, (nfds_t)n, &ts, NULL);
}

/* The main loop: timed work, one chunk of AVR time, the inputs, the pacing; until told to stop. */
static void run_loop(int use_stdin, int udp)
{
	const uint64_t chunk = (uint64_t)(CHUNK_S * SIM_FREQUENCY);
	pacer_t pacer = {.wall0 = wall_now(), .sim0 = 0, .last_speed = sim.speed, .was_paused = sim.paused};
	int eeprom_check = 0, halted = 0;
	while (!sim.quit && !stop_signal) {
		double now = sim_time(&sim);
		if (sim.quit_at >= 0 && now >= sim.quit_at)
			break;
		do_timed(now);
		if (!sim.paused)
			run_chunk(chunk, &halted);
		int blocked = bridge_service(&sim.bridge);
		if (udp >= 0)
			read_live_udp(&sim, udp);
		if (use_stdin && read_stdin(&sim) < 0)
			break;	/* whoever drove us is gone */
		if (++eeprom_check >= 200) {
			eeprom_check = 0;
			sim_save_eeprom(&sim);
		}
		double wait = pacing_wait(&pacer, blocked);
		if (wait > 0)
			wait_for_input(wait, use_stdin, udp, blocked);
	}
}

int main(int argc, char **argv)
{
	options_t o;
	setvbuf(stdout, NULL, _IOLBF, 0);
	int status = parse_options(argc, argv, &o);
	if (status >= 0)
		return status;
	if (make_avr(o.elf_path) < 0 || make_board(&o) < 0)
		return 1;
	int udp = -1;
	if (o.live_port && (udp = open_live_udp(o.live_port)) < 0)
		return 1;
	if (bridge_plug(&sim.bridge) < 0) {
		fprintf(stderr, "simnano: cannot make the pty%s%s: %s\n", o.pty_path ? " at " : "",
			o.pty_path ? o.pty_path : "", strerror(errno));
		return 1;
	}
	if (o.use_stdin)
		fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
	signal(SIGINT, on_signal);
	signal(SIGTERM, on_signal);
	signal(SIGHUP, on_signal);
	signal(SIGPIPE, SIG_IGN);

	sim.speed = o.speed;
	sim.paused = o.start_paused;
	sim.run_until = -1;
	sim.quit_at = o.until;
	sim.report_interval = o.report;
	sim.next_report = o.report;
	sim.boots = 1;
	printf("pty %s\n", sim.bridge.slave_name);
	if (o.pty_path)
		printf("link %s\n", o.pty_path);
	printf("ready elf=%s t=%.6f\n", o.elf_path, sim_time(&sim));

	run_loop(o.use_stdin, udp);

	sim_save_eeprom(&sim);
	bridge_close(&sim.bridge);
	if (sim.bridge.uart_log)
		fclose(sim.bridge.uart_log);
	printf("bye t=%.6f\n", sim_time(&sim));
	return sim.exit_code;
}
