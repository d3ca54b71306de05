/* hal_timer for the ATmega328P. Timer1 is owned by hal_pwm (20 kHz, TOP 799); it must be
 * running (hal_pwm_init) for the stamps to be exact. */
#include "hal_timer.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#include "control.h"
#include "hal_pwm.h"

#define TIMER2_TICK_S (128.0f / (float)F_CPU)   /* clk/128: 8 us */

static uint8_t postscale = 1;
static volatile uint8_t sub;

float hal_control_timer_start(float period_s)
{
    uint16_t total = (uint16_t)(period_s / TIMER2_TICK_S + 0.5f);
    if (total < 2)
        total = 2;
    uint16_t n = (uint16_t)((total + 255u) / 256u);   /* fewest postscaled periods ... */
    while (total % n && total / n > 1)                /* ... that divide the total exactly */
        n++;
    uint16_t top = (uint16_t)(total / n);
    if (top > 256)
        top = 256;
    uint8_t s = SREG;
    cli();
    TCCR2A = _BV(WGM21);                 /* CTC on OCR2A */
    TCCR2B = _BV(CS22) | _BV(CS20);      /* clk/128 */
    OCR2A = (uint8_t)(top - 1);
    TCNT2 = 0;
    postscale = (uint8_t)n;
    sub = 0;
    TIFR2 = _BV(OCF2A);
    TIMSK2 = _BV(OCIE2A);
    /* Timer0: free-running clk/64, the coarse half of the cycle stamps */
    TCCR0A = 0;
    TCCR0B = _BV(CS01) | _BV(CS00);
    SREG = s;
    return (float)(n * top) * TIMER2_TICK_S;
}

/* One Timer2 compare: every postscale-th is a control period. Interrupts disabled. */
static void compare(void)
{
    if (++sub < postscale)
        return;
    sub = 0;
    control_on_tick();
}

void hal_control_irq_mask(uint8_t masked)
{
    if (masked) {
        TIMSK2 = 0;
        return;
    }
    /* A compare while masked left OCF2A set. The AVR takes that interrupt once OCIE2A is set
     * again; simavr 1.6 raises a timer interrupt only at the compare itself, and would lose the
     * period. So the pending compare runs here, the same on both. */
    uint8_t s = SREG;
    cli();
    TIMSK2 = _BV(OCIE2A);
    if (TIFR2 & _BV(OCF2A)) {
        TIFR2 = _BV(OCF2A);              /* write one to clear, as the vector would */
        compare();
    }
    SREG = s;
}

ISR(TIMER2_COMPA_vect) { compare(); }

uint16_t hal_stamp_cycles(hal_stamp_t from, hal_stamp_t to)
{
    /* coarse: within 64 cycles of the truth; fine: the truth modulo the PWM period. The truth is
     * coarse + d with d = fine - coarse modulo the period, taken in [-period / 2, period / 2).
     * In 16 bits and without a division (an int32 % costs some 600 cycles; this loop turns at
     * most 21 times): the period stamps its own work with it. */
    const int16_t period = (int16_t)HAL_PWM_PERIOD;
    int16_t coarse = (int16_t)((uint8_t)((uint8_t)(to >> 16) - (uint8_t)(from >> 16)) * 64);
    int16_t fine = (int16_t)((uint16_t)to - (uint16_t)from);
    if (fine < 0)
        fine = (int16_t)(fine + period);
    int16_t d = (int16_t)(fine - coarse);      /* in (-16384, period) */
    while (d < -period / 2)
        d = (int16_t)(d + period);
    if (d >= period / 2)
        d = (int16_t)(d - period);
    return (uint16_t)(coarse + d);
}
