/* mcp2515_model: a register-level model of the MCP2515 behind hal_spi.h, for host builds of the
 * CAN firmware (firmware/host/can_host.c). It is written from the data sheet (DS20001801J), not
 * from the driver, and it checks what the data sheet requires of a driver: configuration-only
 * registers (CNF1..3, TXRTSCTRL, masks, filters) written only in configuration mode, read-only
 * registers and bits left alone, BIT MODIFY only on bit-modifiable registers, a TX buffer not
 * loaded while its request is pending. Each breach is counted with a message.
 *
 * Modelled: the SPI instructions RESET, READ, WRITE, BIT MODIFY, READ STATUS, RX STATUS,
 * READ RX BUFFER, LOAD TX BUFFER, RTS; modes (a requested mode is entered after a few CANSTAT
 * reads, as the real chip waits for bus idle); acceptance masks and filters, RXB0 roll-over,
 * RX0OVR/RX1OVR; TX priority; the INT pin; ABAT. A requested TX frame leaves at the end of the
 * next SPI transaction (an instant bus with one acknowledging listener) into an out queue; with
 * the acknowledgement off it stays pending with TXERR set and TEC rising. Not modelled: bit
 * timing itself (the CNF values are checked by the tests), error frames, sleep/wake, RXnBF and
 * TXnRTS pins, CLKOUT. */
#ifndef KAPPA_MCP2515_MODEL_H
#define KAPPA_MCP2515_MODEL_H

#include <stdint.h>

/* A frame arriving from the bus: 1 stored in RXB0/RXB1, 0 not accepted (filters, not in a
 * receiving mode), -1 lost to an overflow (EFLG RXnOVR set). */
int model_deliver(uint32_t id, int extended, int remote, int dlc, const uint8_t *data);
/* The oldest frame the chip sent: 1 and the frame, or 0 when none. */
int model_take(uint32_t *id, uint8_t *dlc, uint8_t *data);
void model_set_ack(int ack);            /* 0: nobody acknowledges (TX stays pending) */
int model_int_active(void);             /* the INT pin is low */
int model_irq_enabled(void);            /* the firmware enabled and did not mask the interrupt */
uint8_t model_reg(uint8_t addr);
int model_log(uint8_t *out, int size);  /* SPI transactions: n, MOSI[n], MISO[n] (n < 256) */
void model_log_clear(void);
int model_violations(char *msg, int size);   /* count, and the first message */

#endif
