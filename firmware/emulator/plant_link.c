/* plant_link: see plant_link.h. */
#include "plant_link.h"

#include <elf.h>
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_timer.h"
#include "mpu6050.h"
#include "sim_cycle_timers.h"
#include "sim_io.h"

enum { PIN_PWM, PIN_DIR1, PIN_DIR2 };

/* ATmega328P data addresses of the Timer1 registers the duty comes from */
#define TCCR1A_ADDR 0x80
#define ICR1L_ADDR 0x86
#define OCR1AL_ADDR 0x88
#define COM1A1_BIT 0x80

static struct {
	const char *path;
	uint32_t period;
	int fd;
	uint8_t level[3];
	double duty;                   /* signed duty in force since `last` */
	avr_cycle_count_t last;        /* cycle of the last drive accumulation */
	double drive;                  /* integral of the signed duty over the period [cycles] */
	int32_t count, target;
	uint32_t spacing;
	int phase;
	int edges_pending;
	uint32_t board_params;         /* --plant-board-params: how many floats of params.board */
	uint16_t board_addr;           /* their data address (0: not found) */
} P = { .period = 8000, .fd = -1 };

static void fail(const char *msg)
{
	fprintf(stderr, "kappa-simavr: plant link: %s%s%s\n", msg, errno ? ": " : "", errno ? strerror(errno) : "");
	exit(2);
}

int plant_link_option(const char *arg, const char *value)
{
	if (!strcmp(arg, "--plant-socket") && value) { P.path = value; return 2; }
	if (!strcmp(arg, "--plant-board-params") && value) {
		P.board_params = (uint32_t)strtoul(value, NULL, 0);
		if (P.board_params > 64) fail("--plant-board-params: at most 64");
		return 2;
	}
	if (!strcmp(arg, "--plant-period") && value) {
		P.period = (uint32_t)strtoul(value, NULL, 0);
		if (P.period < 100) fail("--plant-period must be >= 100 cycles");
		return 2;
	}
	return 0;
}

int plant_link_enabled(void) { return P.fd >= 0; }

static avr_t *AVR;

/* The data address of the firmware's board parameter table: the last `count` floats of its
 * `params` object (firmware/src/params.h: params_t ends with float board[]), from the ELF's
 * symbol table. 0 if the ELF has no such symbol. */
static uint16_t board_params_address(const char *elf, uint32_t count)
{
	FILE *f = fopen(elf, "rb");
	Elf32_Ehdr eh;
	uint16_t found = 0;
	if (!f) return 0;
	if (fread(&eh, sizeof eh, 1, f) != 1 || memcmp(eh.e_ident, ELFMAG, SELFMAG) || eh.e_ident[EI_CLASS] != ELFCLASS32 ||
	    eh.e_shentsize != sizeof(Elf32_Shdr)) { fclose(f); return 0; }
	Elf32_Shdr *sh = calloc(eh.e_shnum, sizeof *sh);
	if (!sh || fseek(f, (long)eh.e_shoff, SEEK_SET) || fread(sh, sizeof *sh, eh.e_shnum, f) != eh.e_shnum) goto done;
	for (unsigned i = 0; i < eh.e_shnum && !found; i++) {
		if (sh[i].sh_type != SHT_SYMTAB || sh[i].sh_link >= eh.e_shnum) continue;
		Elf32_Shdr *strs = &sh[sh[i].sh_link];
		char *names = malloc(strs->sh_size + 1);
		Elf32_Sym *syms = malloc(sh[i].sh_size);
		if (names && syms && !fseek(f, (long)strs->sh_offset, SEEK_SET) && fread(names, 1, strs->sh_size, f) == strs->sh_size &&
		    !fseek(f, (long)sh[i].sh_offset, SEEK_SET) && fread(syms, 1, sh[i].sh_size, f) == sh[i].sh_size) {
			names[strs->sh_size] = 0;
			for (size_t k = 0; k < sh[i].sh_size / sizeof *syms; k++) {
				Elf32_Sym *y = &syms[k];
				if (y->st_name < strs->sh_size && !strcmp(names + y->st_name, "params") &&
				    y->st_size >= 4 * count && (y->st_value & 0xFF0000u) == 0x800000u) {
					found = (uint16_t)((y->st_value & 0xFFFFu) + y->st_size - 4 * count);
					break;
				}
			}
		}
		free(names);
		free(syms);
	}
done:
	free(sh);
	fclose(f);
	return found;
}

/* Signed duty the H-bridge sees now: direction from the PB0/PB2 pins, magnitude from OCR1A /
 * (ICR1 + 1) while OC1A is connected (COM1A1). simavr 1.6 does not drive the OC1A pin right in
 * fast-PWM mode 14 (it clears it in the cycle it sets it), so the duty is taken from the
 * registers the pin would follow, re-read at every change of OCR1A and of the pins. */
static double drive_now(void)
{
	const uint8_t *d = AVR->data;
	if (!(d[TCCR1A_ADDR] & COM1A1_BIT)) return 0.0;
	unsigned ocr = d[OCR1AL_ADDR] | (d[OCR1AL_ADDR + 1] << 8), top = (d[ICR1L_ADDR] | (d[ICR1L_ADDR + 1] << 8)) + 1u;
	double duty = ocr >= top ? 1.0 : (double)ocr / top;
	return duty * ((int)P.level[PIN_DIR1] - (int)P.level[PIN_DIR2]);
}

static void accumulate(avr_cycle_count_t now)
{
	P.drive += P.duty * (double)(now - P.last);
	P.last = now;
}

static void pin_change(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	accumulate(AVR->cycle);
	P.level[(int)(intptr_t)param] = (uint8_t)(value & 1u);
	P.duty = drive_now();
}

static void ocr_change(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)value; (void)param;
	accumulate(AVR->cycle);
	P.duty = drive_now();
}

static void drive_encoder_pins(avr_t *avr);

/* one quadrature edge towards the target; phase sequence 00 01 11 10 (B:A) is forward */
static avr_cycle_count_t edge_tick(avr_t *avr, avr_cycle_count_t when, void *param)
{
	(void)param;
	if (P.count == P.target) { P.edges_pending = 0; return 0; }
	int forward = P.target > P.count;
	P.phase = (P.phase + (forward ? 1 : 3)) & 3;
	P.count += forward ? 1 : -1;
	drive_encoder_pins(avr);
	if (P.count == P.target) { P.edges_pending = 0; return 0; }
	return when + P.spacing;
}

static int io_all(int write_side, void *buf, size_t n)
{
	uint8_t *p = buf;
	while (n) {
		ssize_t r = write_side ? write(P.fd, p, n) : read(P.fd, p, n);
		if (r < 0 && errno == EINTR) continue;
		if (r <= 0) return -1;
		p += r;
		n -= (size_t)r;
	}
	return 0;
}

static void drive_encoder_pins(avr_t *avr)
{
	static const uint8_t seq[4] = { 0, 1, 3, 2 };
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2), seq[P.phase] & 1);
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 3), seq[P.phase] >> 1);
}

static avr_cycle_count_t period_tick(avr_t *avr, avr_cycle_count_t when, void *param)
{
	(void)param;
	if (P.fd < 0) return 0;
	/* re-assert the encoder lines: the firmware's pull-up writes (PORTD) also drive them in
	 * simavr, and a real encoder holds its outputs whatever the MCU writes */
	drive_encoder_pins(avr);
	accumulate(when);
	P.duty = drive_now();          /* TCCR1A may have changed without an event */
	uint8_t rec[24 + 4 * 64];
	uint64_t cycle = when;
	double drive = P.drive;
	uint32_t period = P.period;
	int32_t count = P.count, target;
	uint8_t answer[12];
	double rate;
	memcpy(rec, &cycle, 8);
	memcpy(rec + 8, &drive, 8);
	memcpy(rec + 16, &period, 4);
	memcpy(rec + 20, &count, 4);
	size_t n = 24;
	if (P.board_params) {            /* the board's parameters as they are now (0 if not found) */
		memset(rec + 24, 0, 4 * P.board_params);
		if (P.board_addr) memcpy(rec + 24, AVR->data + P.board_addr, 4 * P.board_params);
		n += 4 * P.board_params;
	}
	P.drive = 0;
	if (io_all(1, rec, n) || io_all(0, answer, sizeof answer)) {
		close(P.fd);                    /* the host left: the firmware runs on, encoder still */
		P.fd = -1;
		return 0;
	}
	memcpy(&target, answer, 4);
	memcpy(&rate, answer + 4, 8);
	P.target = target;
	mpu6050_set_rate(0.0, 0.0, rate);
	int32_t left = P.target > P.count ? P.target - P.count : P.count - P.target;
	if (left) {
		P.spacing = P.period / (uint32_t)left;
		if (P.spacing < 1) P.spacing = 1;
		if (!P.edges_pending) {
			P.edges_pending = 1;
			avr_cycle_timer_register(avr, P.spacing / 2 + 1, edge_tick, NULL);
		}
	}
	return when + P.period;
}

/* A reset (the watchdog) clears every cycle timer: start the lockstep again, with the
 * encoder lines as they were (a real encoder does not move because the MCU resets). */
static void plant_reset(avr_io_t *io)
{
	if (P.fd < 0) return;
	accumulate(io->avr->cycle);
	P.edges_pending = 0;
	drive_encoder_pins(io->avr);
	avr_cycle_timer_register(io->avr, P.period, period_tick, NULL);
}

static avr_io_t plant_io = { .kind = "kappa-plant-link", .reset = plant_reset };

void plant_link_init(avr_t *avr, const char *elf)
{
	struct sockaddr_un a = { .sun_family = AF_UNIX };
	if (!P.path) return;
	AVR = avr;
	if (P.board_params && elf) {
		P.board_addr = board_params_address(elf, P.board_params);
		if (!P.board_addr) fprintf(stderr, "kappa-simavr: plant link: no `params` symbol in %s: board parameters sent as 0\n", elf);
	}
	if (strlen(P.path) >= sizeof a.sun_path) fail("socket path too long");
	strcpy(a.sun_path, P.path);
	P.fd = socket(AF_UNIX, SOCK_STREAM, 0);
	if (P.fd < 0 || connect(P.fd, (struct sockaddr *)&a, sizeof a) < 0) fail("cannot connect to the host");
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 1), pin_change, (void *)(intptr_t)PIN_PWM);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('1'), TIMER_IRQ_OUT_PWM0), ocr_change, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 0), pin_change, (void *)(intptr_t)PIN_DIR1);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 2), pin_change, (void *)(intptr_t)PIN_DIR2);
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2), 0);
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 3), 0);
	P.last = avr->cycle;
	avr_register_io(avr, &plant_io);
	avr_cycle_timer_register(avr, P.period, period_tick, NULL);
}
