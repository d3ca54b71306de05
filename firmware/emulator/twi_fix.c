/* twi_fix: see twi_fix.h. */
#include "twi_fix.h"

#include <stddef.h>
#include <stdlib.h>

#include "avr_twi.h"
#include "sim_io.h"

/* ATmega328P data addresses and bits (datasheet ch. 22.9) */
#define TWCR_ADDR 0xBC
#define TWSR_ADDR 0xB9
#define TWINT     0x80
/* TWSR status codes, master transmitter (datasheet table 22-2; avr-libc util/twi.h) */
#define TW_MT_SLA_ACK   0x18
#define TW_MT_SLA_NACK  0x20
#define TW_MT_DATA_ACK  0x28
#define TW_MT_DATA_NACK 0x30

/* One per core: the in-process boards (inproc.c) run several in one process. */
typedef struct {
	avr_io_write_t simavr_write;   /* simavr's own TWCR handler, called first */
	void *simavr_param;
	int sla_w_sent;                /* the next status is SLA+W's */
	avr_t *avr;
} fix_t;

static void twcr_write(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
	fix_t *F = param;
	F->simavr_write(avr, addr, v, F->simavr_param);
	if (v & TWINT)                  /* writing one clears the flag (bug 1) */
		avr->data[TWCR_ADDR] &= (uint8_t)~TWINT;
}

static void bus_event(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	fix_t *F = param;
	avr_twi_msg_irq_t m = { .u.v = value };
	if (m.u.twi.msg & TWI_COND_START)   /* simavr sends START with the SLA+R/W byte */
		F->sla_w_sent = !(m.u.twi.addr & 1);
}

static void status_event(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	fix_t *F = param;
	avr_t *avr = F->avr;
	if (!F->sla_w_sent)
		return;
	F->sla_w_sent = 0;
	uint8_t code = value & 0xF8, fixed = code == TW_MT_DATA_ACK ? TW_MT_SLA_ACK
	                                   : code == TW_MT_DATA_NACK ? TW_MT_SLA_NACK : code;
	/* TWSR is set before this IRQ and TWINT after it: the driver reads the fixed code */
	avr->data[TWSR_ADDR] = (uint8_t)((avr->data[TWSR_ADDR] & 0x07) | fixed);
}

void *twi_fix_init(avr_t *avr)
{
	int io = AVR_DATA_TO_IO(TWCR_ADDR);
	if (!avr->io[io].w.c)
		return NULL;                /* no TWI module: nothing to fix */
	fix_t *F = calloc(1, sizeof *F);   /* lives as long as the core: the caller frees it after */
	if (!F)
		return NULL;
	F->simavr_write = avr->io[io].w.c;
	F->simavr_param = avr->io[io].w.param;
	F->avr = avr;
	avr->io[io].w.c = twcr_write;
	avr->io[io].w.param = F;
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), bus_event, F);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_STATUS), status_event, F);
	return F;
}
