/* hal_encoder for the ATmega328P. */
#include "hal_encoder.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#include "encoder.h"

void hal_encoder_init(void)
{
    DDRD &= (uint8_t)~(_BV(PD2) | _BV(PD3));
    PORTD |= _BV(PD2) | _BV(PD3);                 /* pull-ups: open-collector encoder outputs */
    EICRA = _BV(ISC00) | _BV(ISC10);              /* any logical change */
    EIFR = _BV(INTF0) | _BV(INTF1);
    EIMSK = _BV(INT0) | _BV(INT1);
}

uint8_t hal_encoder_pins(void) { return (uint8_t)((PIND >> 2) & 3u); }

ISR(INT0_vect) { encoder_on_edge(hal_encoder_pins()); }

ISR(INT1_vect, ISR_ALIASOF(INT0_vect));
