/* hal_pwm for the ATmega328P. */
#include "hal_pwm.h"

#include <avr/io.h>

void hal_pwm_init(void)
{
    PORTB &= (uint8_t)~(_BV(PB0) | _BV(PB1) | _BV(PB2));
    DDRB |= _BV(PB0) | _BV(PB1) | _BV(PB2);
    ICR1 = HAL_PWM_PERIOD - 1;
    OCR1A = 0;
    TCCR1A = _BV(WGM11);                               /* mode 14: fast PWM, TOP = ICR1 */
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS10);      /* clk/1 */
}

void hal_pwm_set(int16_t duty)
{
    if (duty == 0) {
        TCCR1A = _BV(WGM11);                           /* OC1A disconnected: pin is PORTB1 = 0 */
        OCR1A = 0;
        PORTB &= (uint8_t)~(_BV(PB0) | _BV(PB2));
        return;
    }
    uint16_t mag = (uint16_t)(duty < 0 ? -duty : duty);
    if (mag > HAL_PWM_PERIOD - 1)
        mag = HAL_PWM_PERIOD - 1;
    if (duty > 0)
        PORTB = (uint8_t)((PORTB & ~_BV(PB2)) | _BV(PB0));
    else
        PORTB = (uint8_t)((PORTB & ~_BV(PB0)) | _BV(PB2));
    OCR1A = mag;
    TCCR1A = _BV(COM1A1) | _BV(WGM11);                 /* non-inverting on OC1A */
}
