/* hal_system: reset cause, watchdog, interrupt enable, idle sleep, cycle markers.
 * The only place (with the other hal_* files) that touches AVR registers. */
#ifndef HAL_SYSTEM_H
#define HAL_SYSTEM_H

#include <stdint.h>

/* Cycle markers: GPIOR0 writes, logged with their cycle by the simavr harness (harmless
 * on a real board). */
enum {
    HAL_MARK_BOOT = 1,        /* main() entered */
    HAL_MARK_STEP_BEGIN = 2,  /* right before kappa_step */
    HAL_MARK_STEP_END = 3,    /* right after kappa_step */
    HAL_MARK_FRAME = 4,       /* a valid frame from the host was dispatched */
    HAL_MARK_DISARM = 5,      /* torque set to 0 and the loop disarmed */
    HAL_MARK_HEARTBEAT_LOST = 6,
    HAL_MARK_FAULT_NAN = 7,
    HAL_MARK_ARM = 8,
    HAL_MARK_CALIBRATE = 9,   /* the two writes that calibrate the cycle stamps at boot */
    HAL_MARK_FAULT_GYRO = 10, /* a law that uses the gyro rate lost the gyro: disarmed */
    HAL_MARK_TICK_BEGIN = 11, /* a control period's work starts ... */
    HAL_MARK_TICK_END = 12,   /* ... and ends */
    HAL_MARK_FAULT_RANGE = 13, /* armed, the angle left the spec's position range: disarmed */
    HAL_MARK_PARAMS_APPLIED = 14, /* control_apply_params: the board parameters (motor, ...) in force */
};

#ifdef __AVR__
#include <avr/io.h>
/* One `out` instruction (1 cycle), inline so it sits right at the measured call. */
static inline void hal_mark(uint8_t value) { GPIOR0 = value; }
#else
static inline void hal_mark(uint8_t value) { (void)value; }
#endif

void hal_system_init(void);          /* read and clear the reset cause */
uint8_t hal_reset_cause(void);        /* MCUSR bits at boot (PORF 1, EXTRF 2, BORF 4, WDRF 8) */
void hal_watchdog_enable(void);       /* about 120 ms */
void hal_watchdog_kick(void);
void hal_irq_enable(void);
void hal_irq_disable(void);
uint8_t hal_irq_save(void);           /* disable, return the previous state */
void hal_irq_restore(uint8_t state);
/* Called with interrupts disabled: enable them and sleep (idle) until the next interrupt,
 * atomically, so a wake-up between the caller's check and the sleep is never lost. */
void hal_sleep_until_irq(void);
void hal_hang(void) __attribute__((noreturn));   /* interrupts off, spin: for the watchdog test */
void hal_busy_wait_ms(uint8_t ms);    /* spin (interrupts as they are): for the overrun test */

#endif
