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
/* 1: hold back the tick; 0: let it run again, first the one that fell due meanwhile (at most one:
 * hold it back for less than a period) */
void hal_control_irq_mask(uint8_t masked);
uint16_t hal_stamp_cycles(hal_stamp_t from, hal_stamp_t to);  /* exact if < 16384 */

/* A stamp and a GPIOR0 marker (hal_system.h) in one fixed instruction sequence, interrupts off:
 * the cycles between the timer read and the marker are the same at every use, whatever the
 * compiler or the linker's relaxation (-mrelax: CALL vs RCALL) does around it, so the boot-time
 * calibration subtracts exactly what a timed interval adds. */
#if defined(__AVR__)
#include <avr/io.h>

/* The stamp's bytes straight from the timers into the 32-bit result: TCNT0 (coarse) by IN into
 * byte 2, then TCNT1 low byte first (which latches the high byte) into bytes 0 and 1 */
#define HAL_STAMP_READ_(t) "clr %D[" t "]\n\tin %C[" t "], %[tcnt0]\n\t" \
    "lds %A[" t "], %[tcnt1l]\n\tlds %B[" t "], %[tcnt1h]\n\t"
#define HAL_STAMP_PORTS_ [tcnt0] "I" (_SFR_IO_ADDR(TCNT0)), [tcnt1l] "i" (_SFR_MEM_ADDR(TCNT1L)), \
    [tcnt1h] "i" (_SFR_MEM_ADDR(TCNT1H)), [gpior0] "I" (_SFR_IO_ADDR(GPIOR0))

static inline __attribute__((always_inline)) hal_stamp_t hal_stamp_then_mark(uint8_t mark)
{
    hal_stamp_t t;
    uint8_t sreg;
    __asm__ __volatile__(
        "in %[s], __SREG__\n\tcli\n\t"
        HAL_STAMP_READ_("t")
        "out %[gpior0], %[m]\n\t"
        "out __SREG__, %[s]"
        : [s] "=&r" (sreg), [t] "=&r" (t)
        : [m] "r" (mark), HAL_STAMP_PORTS_
        : "memory");
    return t;
}

static inline __attribute__((always_inline)) hal_stamp_t hal_mark_then_stamp(uint8_t mark)
{
    hal_stamp_t t;
    uint8_t sreg;
    __asm__ __volatile__(
        "in %[s], __SREG__\n\tcli\n\t"
        "out %[gpior0], %[m]\n\t"
        HAL_STAMP_READ_("t")
        "out __SREG__, %[s]"
        : [s] "=&r" (sreg), [t] "=&r" (t)
        : [m] "r" (mark), HAL_STAMP_PORTS_
        : "memory");
    return t;
}

static inline __attribute__((always_inline)) void hal_stamp_calibrate(uint8_t mark, hal_stamp_t *from, hal_stamp_t *to)
{
    hal_stamp_t a, b;
    uint8_t sreg;
    __asm__ __volatile__(
        "in %[s], __SREG__\n\tcli\n\t"
        HAL_STAMP_READ_("a")
        "out %[gpior0], %[m]\n\t"
        "out %[gpior0], %[m]\n\t"
        HAL_STAMP_READ_("b")
        "out __SREG__, %[s]"
        : [s] "=&r" (sreg), [a] "=&r" (a), [b] "=&r" (b)
        : [m] "r" (mark), HAL_STAMP_PORTS_
        : "memory");
    *from = a;
    *to = b;
}
#else
hal_stamp_t hal_stamp_then_mark(uint8_t mark);
hal_stamp_t hal_mark_then_stamp(uint8_t mark);
void hal_stamp_calibrate(uint8_t mark, hal_stamp_t *from, hal_stamp_t *to);
#endif

#endif
