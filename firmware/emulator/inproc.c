/*
 * libkappa-simavr.so: the emulated board inside the host process, for a fast PIL.
 *
 * The same core as kappa-simavr (harness.c): libsimavr's ATmega328P at 16 MHz running the real
 * firmware ELF, UART0 without simavr's stdio echo, sleeping firmware costing no wall time (no
 * usleep), simavr 1.6's TWI bugs fixed (twi_fix.c). What differs is the link and the clock:
 * UART0 is two byte queues the caller fills and drains through these functions (host side:
 * kappa.host.transport_inproc, through ctypes), and the core runs only inside ksim_run, until
 * the firmware has written a given byte to UDR0 (the frame delimiter 0x00) or a cycle budget is
 * spent. No pty, no poll timeout, no second process to be scheduled: a PIL_STEP round trip is
 * one function call that runs exactly the cycles the firmware needs to answer it.
 *
 * The UART keeps simavr's byte timing (10 bit times per byte at the baud the firmware set in
 * UBRR0/U2X0): the emulated time a frame takes is the chip's. Several boards may live in one
 * process (no global state but the thread's `running`, set only inside ksim_run).
 *
 *   ksim_t *k = ksim_open("kappa.elf");             NULL: see ksim_error()
 *   ksim_write(k, bytes, n);                         host -> firmware (queued, fed while the FIFO has room)
 *   ksim_run(k, max_cycles, 0x00);                   KSIM_STOP_BYTE, KSIM_BUDGET, KSIM_DONE, KSIM_CRASHED
 *   n = ksim_read(k, buf, size);                     firmware -> host
 *   ksim_marks(k, out, from, max);                   GPIOR0/1/2 writes (the harness's --markers log)
 *   ksim_close(k);
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"
#include "avr_uart.h"
#include "twi_fix.h"

#define FREQ_HZ  16000000u
#define BUF_SIZE 65536
#define GPIOR0_ADDR 0x3E           /* data-space addresses of the marker registers (as harness.c) */
#define GPIOR1_ADDR 0x4A
#define GPIOR2_ADDR 0x4B
#define MARKS_MAX   (1u << 22)     /* marker records kept (64 MiB); later ones are counted, not kept */

enum { KSIM_STOP_BYTE = 0, KSIM_BUDGET = 1, KSIM_DONE = 2, KSIM_CRASHED = 3 };

typedef struct { uint8_t b[BUF_SIZE]; size_t head, len; } ring_t;

/* A GPIOR0/1/2 write, as the harness logs it: avr->cycle at the writing instruction. */
typedef struct { uint64_t cycle; uint32_t value, reg; } ksim_mark_t;

typedef struct ksim {
	avr_t *avr;
	void *twi_fix;
	ring_t rx, tx;                 /* host->avr, avr->host */
	int xon;                       /* the uart's input FIFO has room */
	int stop_byte, stop_seen;      /* ksim_run's stop condition */
	uint64_t instructions;         /* avr_run calls (instructions, or one per sleep) */
	uint64_t sleep_cycles;         /* cycles spent asleep (SLEEP until an interrupt) */
	uint64_t dropped;              /* avr->host bytes lost to a full ring */
	uint64_t run_ns;               /* thread CPU time spent inside ksim_run */
	ksim_mark_t *marks;            /* marker log */
	size_t n_marks, cap_marks;
	uint64_t marks_lost;
} ksim_t;

static char error[256];
static __thread ksim_t *running;   /* the board inside ksim_run, for the sleep hook (ctypes lets
                                      * go of the GIL: boards may run in several threads at once) */

const char *ksim_error(void) { return error; }

static void ring_put(ring_t *r, uint8_t v, uint64_t *dropped)
{
	if (r->len == BUF_SIZE) { r->head = (r->head + 1) % BUF_SIZE; r->len--; if (dropped) ++*dropped; }
	r->b[(r->head + r->len++) % BUF_SIZE] = v;
}

static void logger(avr_t *avr, const int level, const char *fmt, va_list ap)
{
	(void)avr;
	if (level <= LOG_ERROR) vfprintf(stderr, fmt, ap);
}

/* SLEEP: simavr has already moved avr->cycle to the next timer event; add no wall time. */
static void sleep_hook(avr_t *avr, avr_cycle_count_t how_long)
{
	(void)avr;
	if (running) running->sleep_cycles += how_long;
}

static void uart_tx_hook(struct avr_irq_t *irq, uint32_t v, void *param)
{
	(void)irq;
	ksim_t *k = param;
	ring_put(&k->tx, (uint8_t)v, &k->dropped);
	if ((int)(uint8_t)v == k->stop_byte) k->stop_seen = 1;
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t v, void *param)
{
	(void)irq;
	if (v) ((ksim_t *)param)->xon = 1;
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t v, void *param)
{
	(void)irq;
	if (v) ((ksim_t *)param)->xon = 0;
}

static void mark(ksim_t *k, avr_t *avr, avr_io_addr_t addr, uint8_t v, uint32_t reg)
{
	avr->data[addr] = v;                        /* the register must still read back */
	if (k->n_marks == k->cap_marks) {
		size_t cap = k->cap_marks ? 2 * k->cap_marks : 4096;
		ksim_mark_t *m = cap <= MARKS_MAX ? realloc(k->marks, cap * sizeof *m) : NULL;
		if (!m) { k->marks_lost++; return; }
		k->marks = m;
		k->cap_marks = cap;
	}
	k->marks[k->n_marks++] = (ksim_mark_t){ avr->cycle, v, reg };
}

static void gpior0_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) { mark(param, avr, addr, v, 0); }
static void gpior1_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) { mark(param, avr, addr, v, 1); }
static void gpior2_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) { mark(param, avr, addr, v, 2); }

/* Host bytes into the uart while its 64-byte input FIFO has room (simavr drops the rest). */
static void pump_rx(ksim_t *k)
{
	avr_irq_t *in = avr_io_getirq(k->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	for (; k->xon && k->rx.len; k->rx.len--, k->rx.head = (k->rx.head + 1) % BUF_SIZE)
		avr_raise_irq(in, k->rx.b[k->rx.head]);
}

ksim_t *ksim_open(const char *elf)
{
	static int logger_set;
	elf_firmware_t fw;
	memset(&fw, 0, sizeof fw);
	if (!logger_set) { avr_global_logger_set(logger); logger_set = 1; }
	if (elf_read_firmware(elf, &fw) != 0) {
		snprintf(error, sizeof error, "cannot read the firmware ELF %s", elf);
		return NULL;
	}
	ksim_t *k = calloc(1, sizeof *k);
	if (!k) { snprintf(error, sizeof error, "out of memory"); return NULL; }
	strcpy(fw.mmcu, "atmega328p");
	fw.frequency = FREQ_HZ;
	k->avr = avr_make_mcu_by_name("atmega328p");
	if (!k->avr) { free(k); snprintf(error, sizeof error, "simavr has no atmega328p"); return NULL; }
	avr_init(k->avr);
	k->avr->frequency = FREQ_HZ;
	avr_load_firmware(k->avr, &fw);
	free(fw.flash);                /* copied into the core's flash */
	k->avr->sleep = sleep_hook;
	k->stop_byte = -1;
	k->xon = 1;

	uint32_t flags = 0;   /* no stdio echo, no usleep on polled UCSR0A reads */
	avr_ioctl(k->avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	avr_irq_register_notify(avr_io_getirq(k->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_tx_hook, k);
	avr_irq_register_notify(avr_io_getirq(k->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook, k);
	avr_irq_register_notify(avr_io_getirq(k->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_hook, k);
	avr_register_io_write(k->avr, GPIOR0_ADDR, gpior0_write, k);
	avr_register_io_write(k->avr, GPIOR1_ADDR, gpior1_write, k);
	avr_register_io_write(k->avr, GPIOR2_ADDR, gpior2_write, k);
	k->twi_fix = twi_fix_init(k->avr);
	return k;
}

void ksim_close(ksim_t *k)
{
	if (!k) return;
	avr_terminate(k->avr);
	free(k->avr);
	free(k->twi_fix);
	free(k->marks);
	free(k);
}

/* Queue n host bytes for the firmware; they enter the uart as ksim_run runs. */
void ksim_write(ksim_t *k, const uint8_t *data, int n)
{
	for (int i = 0; i < n; i++) ring_put(&k->rx, data[i], NULL);
}

/* Bytes the firmware sent, up to size; returns how many. */
int ksim_read(ksim_t *k, uint8_t *buf, int size)
{
	int n = 0;
	for (; n < size && k->tx.len; n++, k->tx.len--, k->tx.head = (k->tx.head + 1) % BUF_SIZE)
		buf[n] = k->tx.b[k->tx.head];
	return n;
}

int ksim_pending(ksim_t *k) { return (int)k->tx.len; }

/* Run until the firmware writes stop_byte to UDR0 (-1: never), max_cycles have passed, or the
 * core stops (sleep with interrupts off) or crashes. */
static uint64_t thread_ns(void)
{
	struct timespec t;
	clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
	return (uint64_t)t.tv_sec * 1000000000u + (uint64_t)t.tv_nsec;
}

int ksim_run(ksim_t *k, uint64_t max_cycles, int stop_byte)
{
	avr_t *avr = k->avr;
	uint64_t t0 = thread_ns();
	avr_cycle_count_t end = avr->cycle + max_cycles;
	int result = KSIM_BUDGET;
	k->stop_byte = stop_byte;
	k->stop_seen = 0;
	running = k;
	while (avr->cycle < end) {
		if (k->rx.len && k->xon) pump_rx(k);
		int state = avr_run(avr);
		k->instructions++;
		if (state == cpu_Done) { result = KSIM_DONE; break; }
		if (state == cpu_Crashed) { result = KSIM_CRASHED; break; }
		if (k->stop_seen) { result = KSIM_STOP_BYTE; break; }
	}
	running = NULL;
	k->stop_byte = -1;
	k->run_ns += thread_ns() - t0;
	return result;
}

uint64_t ksim_cycles(ksim_t *k) { return k->avr->cycle; }
uint64_t ksim_instructions(ksim_t *k) { return k->instructions; }
uint64_t ksim_sleep_cycles(ksim_t *k) { return k->sleep_cycles; }
uint64_t ksim_dropped(ksim_t *k) { return k->dropped; }
uint64_t ksim_run_ns(ksim_t *k) { return k->run_ns; }

/* Marker records from index `from` on, up to max; returns how many were copied. */
int ksim_marks(ksim_t *k, ksim_mark_t *out, uint64_t from, int max)
{
	int n = 0;
	for (; n < max && from + n < k->n_marks; n++) out[n] = k->marks[from + n];
	return n;
}
uint64_t ksim_mark_count(ksim_t *k) { return k->n_marks; }
uint64_t ksim_marks_lost(ksim_t *k) { return k->marks_lost; }
