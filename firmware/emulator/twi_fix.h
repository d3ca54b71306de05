/* twi_fix: make simavr 1.6's TWI master behave like the ATmega328P's, for polling drivers.
 *
 * Two bugs of Debian's simavr 1.6 that a polling TWI driver such as firmware/src/hal_twi.c
 * trips over (both fixed upstream after 1.6):
 *   1. TWINT is never cleared by writing a one to it (simavr issue #453): a driver that writes
 *      TWCR and then waits for TWINT sees the flag at once and reads the previous TWSR.
 *      Here: after simavr has handled a TWCR write with TWINT set, the flag is cleared; the
 *      bus event that follows sets it again, with its status, as on the chip.
 *   2. SLA+W is reported with the data codes, TWSR 0x28 / 0x30 where the chip says
 *      0x18 (SLA+W sent, ACK) / 0x20 (NACK) (simavr issue #137, PR #401). Here: the status
 *      that follows an SLA+W gets the chip's code.
 * The harness installs them on every run (they change nothing for code that does not use TWI).
 */
#ifndef KAPPA_TWI_FIX_H
#define KAPPA_TWI_FIX_H

#include "sim_avr.h"

/* after avr_init (the TWI module's handlers must be registered); returns the fix's state, to
 * free() once the core is gone (NULL: no TWI module). One per core, so several cores may run
 * in one process (inproc.c). */
void *twi_fix_init(avr_t *avr);

#endif
