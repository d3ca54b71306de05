/* hal_system for the ATmega328P. */
#include "hal_system.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/delay.h>

static uint8_t reset_cause __attribute__((section(".noinit")));

/* Runs before main and before .data/.bss are set up: after a watchdog reset the WDT stays
 * on at its shortest period, so it must be stopped before the C start-up can run out of it. */
void hal_early_init(void) __attribute__((naked, used, section(".init3")));
void hal_early_init(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

void hal_system_init(void) { set_sleep_mode(SLEEP_MODE_IDLE); }

uint8_t hal_reset_cause(void) { return reset_cause; }

void hal_watchdog_enable(void) { wdt_enable(WDTO_120MS); }

void hal_watchdog_kick(void) { wdt_reset(); }

void hal_irq_enable(void) { sei(); }

void hal_irq_disable(void) { cli(); }

uint8_t hal_irq_save(void)
{
    uint8_t s = SREG;
    cli();
    return s;
}

void hal_irq_restore(uint8_t state) { SREG = state; }

void hal_sleep_until_irq(void)
{
    sleep_enable();
    sei();            /* the instruction after sei runs before any interrupt: no lost wake-up */
    sleep_cpu();
    sleep_disable();
}

void hal_busy_wait_ms(uint8_t ms)
{
    while (ms--)
        _delay_ms(1);                /* interrupts that run meanwhile make it longer */
}

void hal_hang(void)
{
    cli();
    for (;;) {
    }
}
