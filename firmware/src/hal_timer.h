/* hal_timer: the control-period interrupt (Timer2) and exact cycle stamps (Timer0 + Timer1).
 *
 * Each control period the hal calls control_on_tick() (control.h) from the Timer2 interrupt
 * with interrupts disabled. Cycle stamps combine Timer0 (clk/64, 8 bit: coarse) and Timer1
 * (clk/1, period HAL_PWM_PERIOD = 800: exact modulo 800): the pair determines every interval
 * shorter than 16384 cycles to the cycle. */
#ifndef HAL_TIMER_H
#define HAL_TIMER_H

#include <stdint.h>

typedef uint32_t hal_stamp_t;

/* Start the periodic interrupt as close to period_s as Timer2 allows (8 us resolution);
 * returns the period in force [s]. */
float hal_control_timer_start(float period_s);
void hal_control_irq_mask(uint8_t masked);   /* 1: hold back the tick (it stays pending) */
hal_stamp_t hal_stamp(void);
uint16_t hal_stamp_cycles(hal_stamp_t from, hal_stamp_t to);  /* exact if < 16384 */

#endif
