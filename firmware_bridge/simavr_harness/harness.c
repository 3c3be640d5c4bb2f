/* flatuav simavr harness: runs the real firmware ELF on a simulated ATmega328P at 16 MHz, bridges
 * USART0 to a pseudo-terminal (simavr's uart_pty part) and records the servo pins' edges.
 *
 *   fuav_harness FIRMWARE.elf TRACE_FILE [--realtime] [--slowdown F] [--max-seconds S]
 *                [--no-timer-patch] [--no-ocr-patch]
 *
 * Prints "PTY <path>" on stdout once the pty is open (the path to open with pyserial: uart_pty
 * also makes /tmp/simavr-uart0, which parallel runs would fight over), then runs until SIGTERM /
 * SIGINT or S simulated seconds, then prints "DONE cycles=<n>". Everything simavr itself prints
 * goes to /dev/null (its timer code printf()s on every reconfiguration).
 *
 * TRACE_FILE lines: "<cycle> <what> <value>" with what = B1 (OC1A, arm tilt), B2 (OC1B, arm
 * yaw), D7 (gripper), D4 (safe-pose indicator) (pin level 0/1 on each change), RX (a byte handed to the AVR's UART, hex), TX (a byte the AVR sent, hex).
 * Cycle 0 is reset; 16 cycles = 1 us.
 *
 * Traps of Debian's simavr 1.6 handled here:
 *  - Timer1 mode 14 (fast PWM, TOP = ICR1) is declared as phase-correct PWM in the mega328
 *    core, so OCR1A/B writes after start are ignored: we patch wgm_op[14] to fast PWM (the
 *    simavr 1.8 definition) unless --no-timer-patch.
 *  - An OCR1x change that keeps the low byte is ignored: see patch_ocr_writes() (--no-ocr-patch
 *    shows the bug). Found here, not in the list.
 *  - uart_pty_stop() can hang: we cancel and join the pty thread ourselves.
 *  - AVR_UART_FLAG_POLL_SLEEP makes a polling firmware 100x slower: cleared.
 *  - Without --realtime simulated time runs hundreds of times faster than the host.
 *    --realtime paces it to the wall clock; --slowdown F (implies --realtime) makes simulated
 *    time run F times slower than the wall clock, so a host that is starved of CPU for a while
 *    (a loaded test machine) does not look like a dead link to the firmware's 250 ms watchdog.
 */
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "avr_ioport.h"
#include "avr_timer.h"
#include "avr_uart.h"
#include "uart_pty.h"

static volatile sig_atomic_t stop_requested;
static avr_t *avr;
static FILE *trace;
static uart_pty_t pty;

static void on_signal(int sig)
{
	(void)sig;
	stop_requested = 1;
}

typedef struct {
	const char *name;
	int last;
	char port;
	int bit;
} pin_t;

static pin_t pins[] = {{"B1", -1, 'B', 1}, {"B2", -1, 'B', 2}, {"D7", -1, 'D', 7}, {"D4", -1, 'D', 4}};

static void pin_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	pin_t *p = (pin_t *)param;
	int level = value & 1;
	if (level == p->last)
		return;
	p->last = level;
	fprintf(trace, "%llu %s %d\n", (unsigned long long)avr->cycle, p->name, level);
}

static void uart_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	fprintf(trace, "%llu %s %02x\n", (unsigned long long)avr->cycle, (const char *)param, value & 0xFF);
}

static int patch_timer1(void)
{
	for (avr_io_t *io = avr->io_port; io; io = io->next) {
		if (io->kind && strcmp(io->kind, "timer") == 0) {
			avr_timer_t *t = (avr_timer_t *)io;
			if (t->name == '1') {
				avr_timer_wgm_t fixed = AVR_TIMER_WGM_ICFASTPWM();
				fixed.size = 16;
				int before = t->wgm_op[14].kind;
				t->wgm_op[14] = fixed;
				return before;
			}
		}
	}
	return -1;
}

/* simavr 1.6 decides whether an OCR1x write changed anything by comparing the 16-bit value before
 * and after the LOW-byte write; the high byte (written first, as the datasheet requires) is then
 * already in place, so a change that keeps the low byte (1091 -> 2243 us: OCR 0x0885 -> 0x1185)
 * looks like no change and is ignored. Wrap the low-byte handlers: hand simavr a different low
 * byte first, then the real one, so every real change is seen. Both calls happen in the same
 * cycle, so no pin event can fall between them. */
typedef struct {
	avr_io_write_t c;
	void *param;
} saved_write_t;
static saved_write_t ocr_saved[2];

static void ocr_low_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
	saved_write_t *s = (saved_write_t *)param;
	s->c(a, addr, (uint8_t)(v ^ 0x01), s->param);
	s->c(a, addr, v, s->param);
}

static int patch_ocr_writes(void)
{
	static const avr_io_addr_t ocr_low[2] = {0x88, 0x8A}; /* OCR1AL, OCR1BL (ATmega328P data space) */
	for (int i = 0; i < 2; i++) {
		int io = AVR_DATA_TO_IO(ocr_low[i]);
		if (!avr->io[io].w.c)
			return -1;
		ocr_saved[i].c = avr->io[io].w.c;
		ocr_saved[i].param = avr->io[io].w.param;
		avr->io[io].w.c = ocr_low_write;
		avr->io[io].w.param = &ocr_saved[i];
	}
	return 0;
}

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv)
{
	if (argc < 3) {
		fprintf(stderr, "usage: %s FIRMWARE.elf TRACE_FILE [--realtime] [--slowdown F] [--max-seconds S] [--no-timer-patch] [--no-ocr-patch]\n", argv[0]);
		return 2;
	}
	int realtime = 0, timer_patch = 1, ocr_patch = 1;
	double max_seconds = 0, slowdown = 1.0;
	for (int i = 3; i < argc; i++) {
		if (!strcmp(argv[i], "--realtime"))
			realtime = 1;
		else if (!strcmp(argv[i], "--no-timer-patch"))
			timer_patch = 0;
		else if (!strcmp(argv[i], "--no-ocr-patch"))
			ocr_patch = 0;
		else if (!strcmp(argv[i], "--slowdown") && i + 1 < argc) {
			slowdown = atof(argv[++i]);
			realtime = 1;
			if (!(slowdown >= 1.0)) {
				fprintf(stderr, "--slowdown must be >= 1\n");
				return 2;
			}
		} else if (!strcmp(argv[i], "--max-seconds") && i + 1 < argc)
			max_seconds = atof(argv[++i]);
		else {
			fprintf(stderr, "unknown argument %s\n", argv[i]);
			return 2;
		}
	}
	/* keep our stdout for the PTY/DONE lines, send simavr's chatter to /dev/null */
	int out_fd = dup(STDOUT_FILENO);
	FILE *out = fdopen(out_fd, "w");
	int devnull = open("/dev/null", O_WRONLY);
	dup2(devnull, STDOUT_FILENO);
	close(devnull);

	trace = fopen(argv[2], "w");
	if (!trace) {
		fprintf(stderr, "cannot open %s: %s\n", argv[2], strerror(errno));
		return 2;
	}
	setvbuf(trace, NULL, _IOFBF, 1 << 20);

	elf_firmware_t fw;
	memset(&fw, 0, sizeof fw);
	if (elf_read_firmware(argv[1], &fw) != 0) {
		fprintf(stderr, "cannot read firmware %s\n", argv[1]);
		return 2;
	}
	avr = avr_make_mcu_by_name("atmega328p");
	if (!avr) {
		fprintf(stderr, "simavr has no atmega328p core\n");
		return 2;
	}
	avr_init(avr);
	avr->log = LOG_ERROR;
	avr_load_firmware(avr, &fw);
	avr->frequency = 16000000;

	int kind_before = timer_patch ? patch_timer1() : -2;
	fprintf(stderr, "timer1 wgm14 kind before patch: %d (pwm=%d, fast_pwm=%d)\n", kind_before,
		avr_timer_wgm_pwm, avr_timer_wgm_fast_pwm);
	if (ocr_patch && patch_ocr_writes() != 0) {
		fprintf(stderr, "no OCR1xL write handlers to wrap\n");
		return 2;
	}

	for (unsigned i = 0; i < sizeof pins / sizeof pins[0]; i++)
		avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(pins[i].port), pins[i].bit),
					pin_hook, &pins[i]);

	uart_pty_init(avr, &pty);
	uart_pty_connect(&pty, '0');
	uint32_t flags = 0;
	avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
	flags &= ~(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
				uart_hook, "RX");
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
				uart_hook, "TX");

	struct sigaction sa;
	memset(&sa, 0, sizeof sa);
	sa.sa_handler = on_signal;
	sigaction(SIGTERM, &sa, NULL);
	sigaction(SIGINT, &sa, NULL);

	fprintf(out, "PTY %s\n", pty.port[0].slavename);
	fflush(out);

	const avr_cycle_count_t max_cycles = max_seconds > 0 ? (avr_cycle_count_t)(max_seconds * 16e6) : 0;
	double t0 = now_s();
	avr_cycle_count_t next_sync = 16000;
	int state = cpu_Running;
	while (!stop_requested) {
		state = avr_run(avr);
		if (state == cpu_Done || state == cpu_Crashed)
			break;
		if (max_cycles && avr->cycle >= max_cycles)
			break;
		if (realtime && avr->cycle >= next_sync) {
			next_sync = avr->cycle + 16000; /* every simulated ms */
			double now = now_s();
			double ahead = avr->cycle / 16e6 * slowdown - (now - t0);
			if (ahead > 0.0005) {
				struct timespec ts = {0, (long)(ahead * 1e9)};
				nanosleep(&ts, NULL);
			} else if (ahead < -0.002) {
				/* we were starved of CPU: do not race to catch up (the firmware would see a
				 * burst of simulated time with no host bytes in it, i.e. a dead link) */
				t0 = now - avr->cycle / 16e6 * slowdown - 0.002;
			}
		}
	}
	fflush(trace);
	fclose(trace);
	fprintf(out, "DONE cycles=%llu state=%d\n", (unsigned long long)avr->cycle, state);
	fflush(out);
	/* uart_pty_stop() can hang in 1.6: stop its thread ourselves */
	pthread_cancel(pty.thread);
	pthread_join(pty.thread, NULL);
	_exit(state == cpu_Crashed ? 3 : 0);
}
