/*
 * kappa-simavr: the kappa project's simavr harness (ATmega328P at 16 MHz).
 *
 *   kappa-simavr [options] firmware.elf      (with --bootloader the ELF may be left out)
 *     --max-cycles N      stop after N cycles (STATE limit)
 *     --timeout S         stop after S seconds of wall time (STATE limit)
 *     --markers FILE      GPIOR0/1/2 write log ("-" = stdout, the default)
 *     --exit-on-marker V  stop (STATE done) when V is written to GPIOR0
 *     --pty               bridge UART0 to a fresh pty; first stdout line "PTY <path>"
 *     --tcp PORT          UART0 to one TCP client at 127.0.0.1:PORT (0: any; another client meanwhile is closed at once); prints "TCP <port>"
 *     --realtime          keep avr->cycle / 16 MHz aligned with the wall clock
 *     --eeprom FILE       load EEPROM from FILE (if it exists), write it back at exit
 *     --quadrature S[:N]  encoder on PD2/PD3 (INT0/INT1): an edge every |S| cycles, S<0 reverse, N edges
 *     --plant-socket P    full-peripheral lockstep with a host plant on Unix socket P
 *     --plant-period C    ... every C cycles (default 8000); see plant_link.h
 *     --mpu6050           an MPU-6050 gyro at TWI address 0x68 (mpu6050.h; rate from the plant link)
 *     --mpu6050-unplug C  ... that stops answering at cycle C
 *     --stdin-watch       stop (STATE stopped) when stdin reaches EOF (parent died)
 *     --input FILE        reads of GPIOR1 return FILE's bytes in order (0 after its end): data
 *                         for a bench firmware (firmware/bench streams its cases so)
 *     --sleep-trace       with every GPIOR0 marker also a line "SLEEP <cycle> <slept>": the
 *                         cycles spent asleep so far (idle time; the total is always on stderr)
 *     --bootloader HEX    an UNO's boot section: HEX (optiboot) in the flash, every reset starts
 *                         at its first address (the BOOTRST fuse), and the board starts as from its
 *                         reset pin (MCUSR EXTRF); opening the port resets it the same way, as the
 *                         UNO's DTR auto-reset does: a TCP client connecting, or on the pty the
 *                         input flush every opener does (pyserial, avrdude: TIOCPKT_FLUSHREAD).
 *                         The ELF is then optional (none: an erased application section)
 *     -v                  pass simavr's own log messages through to stderr
 *
 * Marker lines: "<cycle> <value>" for GPIOR0, "<cycle> <value> <reg>" for GPIOR1/2.
 * <cycle> is avr->cycle at the start of the writing instruction.
 * At exit: "CYCLES <n>", "SLEPT <cycles asleep>" and "STATE <done|crashed|limit|stopped>" on stderr.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"
#include "sim_cycle_timers.h"
#include "avr_uart.h"
#include "avr_eeprom.h"
#include "avr_ioport.h"
#include "plant_link.h"            /* full-peripheral runs: --plant-socket (plant_link.c) */
#include "mpu6050.h"               /* --mpu6050 (mpu6050.c) */
#include "twi_fix.h"               /* simavr 1.6 TWI bugs (twi_fix.c) */

#define FREQ_HZ      16000000u
#define GPIOR0_ADDR  0x3E          /* data-space addresses */
#define GPIOR1_ADDR  0x4A
#define GPIOR2_ADDR  0x4B
#define EECR_ADDR    0x3F
#define MCUSR_ADDR   0x54          /* reset flags: EXTRF is bit 1 */
#define MCUSR_EXTRF  0x02
#define EEPROM_SIZE  1024
#define BATCH        2048          /* instructions between host-side service passes ... */
#define QUANTUM      32000         /* ... or this many cycles (2 ms), whichever is first */
#define BUF_SIZE     65536

typedef struct { uint8_t b[BUF_SIZE]; size_t head, len; } ring_t;

static struct {
	avr_t *avr;
	FILE *out, *markers;
	int verbose, realtime, stdin_watch, markers_dirty;
	long long max_cycles, exit_marker;
	double timeout_s;
	const char *eeprom_path;
	uint8_t *eeprom_live;          /* simavr's own buffer; freed when the core terminates */
	uint8_t eeprom_copy[EEPROM_SIZE];
	int eeprom_dirty;
	int host_fd, listen_fd;        /* UART bridge: pty master or TCP client; listener */
	int xon;                       /* uart input FIFO has room (XON/XOFF irqs) */
	ring_t rx, tx;                 /* host->avr, avr->host */
	long quad_step, quad_left;     /* --quadrature */
	int quad_phase;
	volatile sig_atomic_t stop;
	int marker_hit;
	struct timespec t0;
	double rt_wall0;               /* --realtime time base: wall s and cycle at one instant */
	avr_cycle_count_t rt_cycle0;
	long rt_slips;
	int bootloader;                /* --bootloader: resets start in the boot section */
	int pty_packet;                /* the pty master in packet mode (TIOCPKT) */
	long pin_resets;               /* resets from the (emulated) reset pin */
	uint8_t *input;                /* --input: the bytes GPIOR1 reads give, and how far */
	size_t input_len, input_at;
	int sleep_trace;               /* --sleep-trace */
	avr_cycle_count_t slept;       /* cycles of avr_run calls that began asleep */
} H = { .host_fd = -1, .listen_fd = -1, .exit_marker = -1, .quad_left = -1 };

/* ---------- small helpers ---------- */

static double now_s(void)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (t.tv_sec - H.t0.tv_sec) + (t.tv_nsec - H.t0.tv_nsec) * 1e-9;
}

static void die(const char *msg)
{
	fprintf(stderr, "kappa-simavr: %s%s%s\n", msg, errno ? ": " : "", errno ? strerror(errno) : "");
	exit(2);
}

static void ring_put(ring_t *r, uint8_t v)
{
	if (r->len == BUF_SIZE) { r->head = (r->head + 1) % BUF_SIZE; r->len--; }  /* drop oldest */
	r->b[(r->head + r->len++) % BUF_SIZE] = v;
}

/* simavr logs through this; silent unless -v (errors always go to stderr). */
static void logger(avr_t *avr, const int level, const char *fmt, va_list ap)
{
	if (H.verbose || level <= LOG_ERROR) vfprintf(stderr, fmt, ap);
}

static void on_signal(int sig) { H.stop = 1; }

/* ---------- markers: GPIOR0/1/2 writes ---------- */

static void gpior_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
	int reg = (int)(intptr_t)param;
	avr->data[addr] = v;                        /* the register must still read back */
	fprintf(H.markers, reg ? "%llu %u %d\n" : "%llu %u\n", (unsigned long long)avr->cycle, v, reg);
	if (reg == 0 && H.sleep_trace)
		fprintf(H.markers, "SLEEP %llu %llu\n", (unsigned long long)avr->cycle, (unsigned long long)H.slept);
	H.markers_dirty = 1;
	if (reg == 0 && v == H.exit_marker) H.marker_hit = 1;
}

/* --input: the next byte of the file for each read of GPIOR1 */
static uint8_t gpior1_read(avr_t *avr, avr_io_addr_t addr, void *param)
{
	return H.input_at < H.input_len ? H.input[H.input_at++] : 0;
}

static void input_load(const char *path)
{
	FILE *f = fopen(path, "rb");
	if (!f) die("cannot open --input file");
	size_t cap = 1 << 16;
	H.input = malloc(cap);
	for (size_t n; H.input && (n = fread(H.input + H.input_len, 1, cap - H.input_len, f)) > 0; ) {
		H.input_len += n;
		if (H.input_len == cap) H.input = realloc(H.input, cap *= 2);
	}
	if (!H.input) die("out of memory for --input");
	fclose(f);
	avr_register_io_read(H.avr, GPIOR1_ADDR, gpior1_read, NULL);
}

static void markers_init(const char *path)
{
	H.markers = (!path || !strcmp(path, "-")) ? H.out : fopen(path, "w");
	if (!H.markers) die("cannot open marker file");
	avr_register_io_write(H.avr, GPIOR0_ADDR, gpior_write, (void *)0);
	avr_register_io_write(H.avr, GPIOR1_ADDR, gpior_write, (void *)1);
	avr_register_io_write(H.avr, GPIOR2_ADDR, gpior_write, (void *)2);
}

/* ---------- EEPROM persistence ---------- */

/* EECR write (after or before simavr's own handler): snapshot on the next step. */
static void eecr_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) { H.eeprom_dirty = 1; }

static void eeprom_init(void)
{
	/* GET with ee == NULL returns simavr's live buffer; it is the only way to reach
	 * all 1024 bytes (1.6 rejects offset + size >= 1024 in GET/SET with a copy). */
	avr_eeprom_desc_t d = { .ee = NULL, .offset = 0, .size = 0 };
	avr_ioctl(H.avr, AVR_IOCTL_EEPROM_GET, &d);
	if (!d.ee) die("EEPROM ioctl failed");
	H.eeprom_live = d.ee;
	FILE *f = fopen(H.eeprom_path, "rb");   /* a missing file means an erased EEPROM */
	if (f) {
		if (fread(H.eeprom_live, 1, EEPROM_SIZE, f) < EEPROM_SIZE)
			fprintf(stderr, "kappa-simavr: short EEPROM file, the rest stays as loaded\n");
		fclose(f);
	}
	memcpy(H.eeprom_copy, H.eeprom_live, EEPROM_SIZE);
	avr_register_io_write(H.avr, EECR_ADDR, eecr_write, NULL);
}

static void eeprom_save(void)
{
	FILE *f = fopen(H.eeprom_path, "wb");
	if (!f || fwrite(H.eeprom_copy, 1, EEPROM_SIZE, f) != EEPROM_SIZE) die("cannot write EEPROM file");
	fclose(f);
}

/* ---------- bootloader and the reset pin ---------- */

/* Intel HEX into the flash: data (00), end (01), segment and linear bases (02, 04); the start
 * addresses (03, 05) say nothing about the flash. simavr 1.6's read_ihex_chunks refuses the
 * start-segment record optiboot's HEX ends with. Returns the lowest address written. */
static uint32_t ihex_load(const char *path, uint8_t *flash, uint32_t size)
{
	FILE *f = fopen(path, "r");
	char line[600];
	uint32_t base = 0, low = UINT32_MAX;
	if (!f) die("cannot open the bootloader HEX");
	while (fgets(line, sizeof line, f)) {
		uint8_t b[260];
		size_t n = 0;
		unsigned v, sum = 0;
		if (line[0] != ':') continue;
		for (const char *c = line + 1; n < sizeof b && sscanf(c, "%2x", &v) == 1; c += 2) { b[n++] = v; sum += v; }
		if (n < 5 || n != b[0] + 5u || (sum & 0xFF)) die("bad record in the bootloader HEX");
		uint32_t addr = base + (b[1] << 8 | b[2]);
		if (b[3] == 0x00) {
			if (addr + b[0] > size) die("bootloader HEX outside the flash");
			memcpy(flash + addr, b + 4, b[0]);
			if (b[0] && addr < low) low = addr;
		}
		else if (b[3] == 0x01) break;
		else if (b[3] == 0x02) base = (b[4] << 8 | b[5]) << 4;
		else if (b[3] == 0x04) base = (uint32_t)(b[4] << 8 | b[5]) << 16;
	}
	fclose(f);
	if (low == UINT32_MAX) die("bootloader HEX holds no data");
	return low;
}

/* The UNO's fuses (high fuse 0xDE: BOOTRST, 256-word boot section) make every reset start at
 * 0x7E00, where optiboot lives: the HEX's lowest address becomes simavr's reset_pc. */
static void bootloader_load(const char *path)
{
	uint32_t start = ihex_load(path, H.avr->flash, H.avr->flashend + 1);
	H.avr->reset_pc = start;
	H.avr->pc = start;
	H.avr->data[MCUSR_ADDR] = MCUSR_EXTRF;   /* as after the reset pin: the bootloader waits */
	H.bootloader = 1;
}

/* The reset pin pulled low and released (the UNO's DTR line through its 100 nF capacitor):
 * a reset with EXTRF, so optiboot waits for avrdude instead of starting the application.
 * Bytes in flight either way are lost, as they are on the chip. */
static void reset_pin(void)
{
	avr_reset(H.avr);                       /* clears the I/O registers, MCUSR among them */
	H.avr->data[MCUSR_ADDR] |= MCUSR_EXTRF;
	H.rx.len = H.tx.len = 0;
	H.xon = 1;                              /* the uart's input FIFO is empty again */
	H.rt_wall0 = now_s();                   /* real time from the reset on */
	H.rt_cycle0 = H.avr->cycle;
	H.pin_resets++;
}

/* ---------- UART0 bridge (pty or TCP) ---------- */

/* UART_IRQ_OUTPUT: a byte the firmware sent. */
static void uart_tx_hook(struct avr_irq_t *irq, uint32_t v, void *param) { ring_put(&H.tx, (uint8_t)v); }

/* XON (param 1) is raised while the uart's 64-byte input FIFO has room, XOFF (param 0)
 * when it is full; bytes raised on UART_IRQ_INPUT after XOFF are dropped by simavr. */
static void uart_flow_hook(struct avr_irq_t *irq, uint32_t v, void *param)
{
	if (v) H.xon = (int)(intptr_t)param;
}

/* Feed queued host bytes into the uart while its input FIFO has room. */
static void uart_pump_rx(void)
{
	avr_irq_t *in = avr_io_getirq(H.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	for (; H.xon && H.rx.len; H.rx.len--, H.rx.head = (H.rx.head + 1) % BUF_SIZE)
		avr_raise_irq(in, H.rx.b[H.rx.head]);
}

static void uart_init(void)
{
	uint32_t flags = 0;   /* no stdio echo, no usleep on polled UCSR0A reads */
	avr_ioctl(H.avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	avr_irq_register_notify(avr_io_getirq(H.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
			uart_tx_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(H.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
			uart_flow_hook, (void *)1);
	avr_irq_register_notify(avr_io_getirq(H.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
			uart_flow_hook, (void *)0);
}

static void pty_open(void)
{
	char name[128];
	struct termios t;
	int master, slave;   /* slave stays open: host close/reopen must not EIO the master */
	if (openpty(&master, &slave, name, NULL, NULL) < 0) die("openpty");
	/* raw mode at once: with the default ECHO the line discipline would bounce the
	 * firmware's output back in as input before the host has opened the port. */
	tcgetattr(slave, &t);
	cfmakeraw(&t);
	tcsetattr(slave, TCSANOW, &t);
	fcntl(master, F_SETFL, O_NONBLOCK);
	if (H.bootloader) {   /* packet mode: the master hears of the slave's input flushes */
		int one = 1;
		if (ioctl(master, TIOCPKT, &one) < 0) die("TIOCPKT");
		H.pty_packet = 1;
	}
	H.host_fd = master;
	fprintf(H.out, "PTY %s\n", name);
	fflush(H.out);
}

static void tcp_listen(int port)
{
	struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons(port),
	                         .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
	socklen_t len = sizeof a;
	int one = 1;
	H.listen_fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK, 0);
	setsockopt(H.listen_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
	if (bind(H.listen_fd, (struct sockaddr *)&a, sizeof a) < 0 || listen(H.listen_fd, 1) < 0)
		die("cannot listen on 127.0.0.1");
	getsockname(H.listen_fd, (struct sockaddr *)&a, &len);
	fprintf(H.out, "TCP %d\n", ntohs(a.sin_port));
	fflush(H.out);
}

/* One service pass: move bytes host<->rings, watch stdin; wait up to timeout_ns. */
static void host_service(long long timeout_ns)
{
	struct pollfd p[3];
	int n = 0, ih = -1, il = -1, is = -1;
	if (H.host_fd >= 0) { ih = n; p[n++] = (struct pollfd){ H.host_fd, POLLIN | POLLPRI | (H.tx.len ? POLLOUT : 0), 0 }; }
	if (H.listen_fd >= 0) { il = n; p[n++] = (struct pollfd){ H.listen_fd, POLLIN, 0 }; }
	if (H.stdin_watch) { is = n; p[n++] = (struct pollfd){ 0, POLLIN, 0 }; }
	struct timespec ts = { timeout_ns / 1000000000LL, timeout_ns % 1000000000LL };
	if (ppoll(p, n, &ts, NULL) <= 0) return;

	if (is >= 0 && (p[is].revents & (POLLIN | POLLHUP))) {
		char c;
		if (read(0, &c, 1) <= 0) H.stop = 1;
	}
	if (il >= 0 && (p[il].revents & POLLIN)) {
		int fd = accept4(H.listen_fd, NULL, NULL, SOCK_NONBLOCK);
		if (fd >= 0 && H.host_fd < 0) {
			int one = 1;   /* a byte-at-a-time protocol (STK500): no Nagle delay on our answers */
			setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
			H.host_fd = fd;
			if (H.bootloader) reset_pin();   /* a client opened the port */
		}
		else if (fd >= 0) close(fd);   /* one client at a time: the next is closed at once, not left waiting */
		return;
	}
	if (ih < 0) return;
	if (p[ih].revents & (POLLIN | POLLPRI)) {
		uint8_t buf[4096];
		ssize_t r = read(H.host_fd, buf, sizeof buf), first = 0;
		if (H.pty_packet && r > 0) {   /* packet mode: a status byte, then data if it is 0 */
			if (buf[0] & TIOCPKT_FLUSHREAD) reset_pin();   /* a program opened the port */
			first = buf[0] == TIOCPKT_DATA ? 1 : r;
		}
		for (ssize_t i = first; i < r; i++) ring_put(&H.rx, buf[i]);
		if (H.listen_fd >= 0 && r > 0) {   /* ACK at once: a client's Nagle waits for it (Linux resets this) */
			int one = 1;
			setsockopt(H.host_fd, IPPROTO_TCP, TCP_QUICKACK, &one, sizeof one);
		}
		if (H.listen_fd >= 0 && (r == 0 || (r < 0 && errno != EAGAIN))) {   /* TCP client left */
			close(H.host_fd);
			H.host_fd = -1;
		}
	}
	while (H.tx.len && H.host_fd >= 0) {        /* write the contiguous part of the ring */
		size_t chunk = H.tx.len < BUF_SIZE - H.tx.head ? H.tx.len : BUF_SIZE - H.tx.head;
		ssize_t w = write(H.host_fd, H.tx.b + H.tx.head, chunk);
		if (w <= 0) break;
		H.tx.head = (H.tx.head + w) % BUF_SIZE;
		H.tx.len -= w;
	}
}

/* ---------- pins: plant-side hooks (encoder now; PWM/direction readers later) ---------- */

/* Quadrature encoder on PD2 (A, INT0) and PD3 (B, INT1). Phase sequence 00,01,11,10
 * (B:A); forward advances it. One edge per call, rescheduled |quad_step| cycles later. */
static avr_cycle_count_t quadrature_tick(avr_t *avr, avr_cycle_count_t when, void *param)
{
	static const uint8_t seq[4] = { 0, 1, 3, 2 };
	if (H.quad_left == 0) return 0;
	H.quad_phase = (H.quad_phase + (H.quad_step > 0 ? 1 : 3)) & 3;
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2), seq[H.quad_phase] & 1);
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 3), seq[H.quad_phase] >> 1);
	if (H.quad_left > 0) H.quad_left--;
	return when + labs(H.quad_step);
}

/* ---------- main loop ---------- */

/* Sleeping firmware: do not usleep inside simavr; time is kept by realtime_wait(). */
static void sleep_hook(avr_t *avr, avr_cycle_count_t how_long) {}

/* Service the host side; in --realtime mode also wait until the wall clock catches up.
 * If the emulation falls behind by more than 20 ms (host too slow, or start-up), the
 * time base slips instead of letting the AVR race to catch up. */
static void realtime_wait(void)
{
	long long ahead_ns = 0;
	if (H.realtime) {
		double wall = now_s() - H.rt_wall0;
		double emu = (H.avr->cycle - H.rt_cycle0) / (double)FREQ_HZ;
		if (emu < wall - 0.020) { H.rt_wall0 += wall - emu; H.rt_slips++; }
		ahead_ns = (long long)((emu - wall) * 1e9);
	}
	if (ahead_ns < 200000) { host_service(0); return; }   /* sleep only if > 0.2 ms ahead */
	double deadline = now_s() + ahead_ns * 1e-9;
	for (double left; (left = deadline - now_s()) > 0 && !H.stop; )
		host_service((long long)(left * 1e9));       /* returns early on host I/O */
}

static const char *run(void)
{
	for (;;) {
		avr_cycle_count_t end = H.avr->cycle + QUANTUM;   /* sleeping adds many cycles a step */
		if (H.max_cycles && end > (avr_cycle_count_t)H.max_cycles) end = H.max_cycles;
		for (int i = 0; i < BATCH && H.avr->cycle < end; i++) {
			avr_cycle_count_t before = H.avr->cycle;
			int asleep = H.avr->state == cpu_Sleeping;
			int state = avr_run(H.avr);
			if (asleep) H.slept += H.avr->cycle - before;   /* a sleep step: no instruction ran */
			if (state == cpu_Done) return "done";       /* core already terminated */
			if (state == cpu_Crashed) return "crashed";
			if (H.eeprom_dirty) {   /* copy now: the buffer is freed if the core terminates */
				memcpy(H.eeprom_copy, H.eeprom_live, EEPROM_SIZE);
				H.eeprom_dirty = 0;
			}
			if (H.marker_hit) return "done";
		}
		if (H.max_cycles && H.avr->cycle >= (avr_cycle_count_t)H.max_cycles) return "limit";
		if (H.timeout_s > 0 && now_s() > H.timeout_s) return "limit";
		if (H.stop) return "stopped";
		if (H.markers_dirty) { fflush(H.markers); H.markers_dirty = 0; }
		if (H.host_fd >= 0 || H.listen_fd >= 0 || H.stdin_watch || H.realtime) realtime_wait();
		uart_pump_rx();
		/* start the encoder; re-arm it after a (watchdog) reset, which clears all timers */
		if (H.quad_step && H.quad_left && !avr_cycle_timer_status(H.avr, quadrature_tick, NULL))
			avr_cycle_timer_register(H.avr, labs(H.quad_step), quadrature_tick, NULL);
	}
}

static void usage(void)
{
	fprintf(stderr, "usage: kappa-simavr [options] firmware.elf (options: see harness.c)\n");
	exit(2);
}

int main(int argc, char **argv)
{
	const char *elf = NULL, *markers = NULL, *bootloader = NULL, *input = NULL;
	int pty = 0, tcp_port = -1, mpu = 0;
	clock_gettime(CLOCK_MONOTONIC, &H.t0);
	/* our protocol owns stdout; any stray library printf goes to stderr */
	H.out = fdopen(dup(1), "w");
	dup2(2, 1);

	for (int i = 1; i < argc; i++) {
		const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
		int has = v != NULL;   /* options with a value consume argv[i + 1] */
		if (!strcmp(a, "--max-cycles") && has) { H.max_cycles = atoll(v); i++; }
		else if (!strcmp(a, "--timeout") && has) { H.timeout_s = atof(v); i++; }
		else if (!strcmp(a, "--markers") && has) { markers = v; i++; }
		else if (!strcmp(a, "--exit-on-marker") && has) { H.exit_marker = atoll(v); i++; }
		else if (!strcmp(a, "--eeprom") && has) { H.eeprom_path = v; i++; }
		else if (!strcmp(a, "--tcp") && has) { tcp_port = atoi(v); i++; }
		else if (!strcmp(a, "--bootloader") && has) { bootloader = v; i++; }
		else if (!strcmp(a, "--quadrature") && has) {
			char *end;
			H.quad_step = strtol(v, &end, 0);
			if (*end == ':') H.quad_left = strtol(end + 1, NULL, 0);
			i++;
		}
		else if (plant_link_option(a, v) == 2) i++;   /* --plant-socket, --plant-period */
		else if (!strcmp(a, "--pty")) pty = 1;
		else if (!strcmp(a, "--mpu6050")) mpu = 1;
		else if (!strcmp(a, "--mpu6050-unplug") && has) { mpu6050_unplug_at(strtoull(v, NULL, 0)); i++; }
		else if (!strcmp(a, "--realtime")) H.realtime = 1;
		else if (!strcmp(a, "--stdin-watch")) H.stdin_watch = 1;
		else if (!strcmp(a, "--input") && has) { input = v; i++; }
		else if (!strcmp(a, "--sleep-trace")) H.sleep_trace = 1;
		else if (!strcmp(a, "-v")) H.verbose = 1;
		else if (a[0] != '-' && !elf) elf = a;
		else usage();
	}
	if ((!elf && !bootloader) || (pty && tcp_port >= 0) || (H.quad_left >= 0 && !H.quad_step)) usage();

	signal(SIGTERM, on_signal);
	signal(SIGINT, on_signal);
	signal(SIGPIPE, SIG_IGN);
	avr_global_logger_set(logger);

	elf_firmware_t fw = { 0 };
	if (elf && elf_read_firmware(elf, &fw) != 0) die("cannot read ELF");
	strcpy(fw.mmcu, "atmega328p");
	fw.frequency = FREQ_HZ;
	H.avr = avr_make_mcu_by_name("atmega328p");
	if (!H.avr) die("simavr has no atmega328p");
	avr_init(H.avr);
	H.avr->frequency = FREQ_HZ;
	if (elf) avr_load_firmware(H.avr, &fw);   /* none: the application section stays erased */
	if (bootloader) bootloader_load(bootloader);
	H.avr->sleep = sleep_hook;

	markers_init(markers);
	if (input) input_load(input);
	uart_init();
	if (H.eeprom_path) eeprom_init();
	if (pty) pty_open();
	if (tcp_port >= 0) tcp_listen(tcp_port);
	twi_fix_init(H.avr);
	if (mpu) mpu6050_init(H.avr);
	plant_link_init(H.avr, elf);                   /* full-peripheral runs; no-op without --plant-socket */

	H.rt_wall0 = now_s();
	H.rt_cycle0 = H.avr->cycle;
	const char *state = run();

	host_service(0);                            /* flush what the firmware sent last */
	if (H.eeprom_path) eeprom_save();
	fflush(H.markers);
	fflush(H.out);
	if (H.realtime) fprintf(stderr, "SLIPS %ld\n", H.rt_slips);
	if (H.bootloader) fprintf(stderr, "PIN_RESETS %ld\n", H.pin_resets);
	fprintf(stderr, "CYCLES %llu\nSLEPT %llu\nSTATE %s\n", (unsigned long long)H.avr->cycle,
	        (unsigned long long)H.slept, state);
	return 0;
}
