/* kappa firmware for the Arduino UNO (ATmega328P, 16 MHz): boot, then the main loop.
 *
 * The control period runs in the timer interrupt (control.c); the main loop handles the
 * serial protocol (app.c: a pass does a bounded amount of work and never waits for the link, so
 * no traffic holds the loop), kicks the watchdog after every pass while the control loop is alive,
 * and sleeps until the next interrupt. Every boot is disarmed. */
#include <stdint.h>

#include "app.h"
#include "control.h"
#include "encoder.h"
#include "hal_encoder.h"
#include "hal_pwm.h"
#include "hal_system.h"
#include "hal_uart.h"
#include "params.h"

#ifndef KAPPA_BAUD
#define KAPPA_BAUD 115200UL
#endif

/* KAPPA_CAN=1: the protocol runs over CAN (MCP2515 on SPI, can_link.h) instead of the UART. */
#if KAPPA_CAN
#include "can_link.h"
#define LINK_INIT() can_link_init()
#define LINK_POLL() can_link_poll()
#define LINK_PENDING() (can_link_rx_pending() || can_link_busy())
#else
#define LINK_INIT() 0
#define LINK_POLL() 0
#define LINK_PENDING() hal_uart_rx_pending()
#endif

int main(void)
{
    hal_system_init();
    hal_mark(HAL_MARK_BOOT);
    uint8_t reset = hal_reset_cause();
    uint8_t eeprom = params_load();
    hal_pwm_init();                  /* output off; Timer1 also runs the cycle stamps */
    hal_encoder_init();
    encoder_init(hal_encoder_pins());
    hal_uart_init(KAPPA_BAUD);
    (void)LINK_INIT();
    control_set_boot_state((uint8_t)((eeprom != KAPPA_EEPROM_LOADED ? KAPPA_STATE_EEPROM_DEFAULTS : 0) |
                                     ((reset & KAPPA_RESET_WATCHDOG) ? KAPPA_STATE_WATCHDOG_RESET : 0)));
    control_init();
    hal_irq_enable();
    app_init(eeprom, reset);
    hal_watchdog_enable();
    for (;;) {
        uint8_t busy = app_poll();
        busy |= LINK_POLL();
        if (control_take_alive())
            hal_watchdog_kick();
        hal_irq_disable();
        if (busy || LINK_PENDING())
            hal_irq_enable();
        else
            hal_sleep_until_irq();
    }
}
