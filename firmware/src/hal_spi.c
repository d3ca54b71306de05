/* hal_spi for the ATmega328P: hardware SPI master, CS on PD7, INT on PD6 (PCINT22). */
#include "hal_spi.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#if KAPPA_CAN
#include "can_link.h"
#endif

static uint8_t irq_on;

void hal_spi_init(void)
{
    PORTD |= _BV(PD7);                           /* CS high before it becomes an output */
    DDRD |= _BV(PD7);
    DDRD &= (uint8_t)~_BV(PD6);                  /* INT: input with pull-up (open drain on */
    PORTD |= _BV(PD6);                           /* some modules) */
    DDRB |= _BV(PB2) | _BV(PB3) | _BV(PB5);      /* SS (H-bridge IN2, already an output), MOSI, SCK */
    DDRB &= (uint8_t)~_BV(PB4);                  /* MISO */
    SPCR = _BV(SPE) | _BV(MSTR);                 /* mode 0, MSB first, F_CPU/4 ... */
    SPSR = _BV(SPI2X);                           /* ... doubled: F_CPU/2 = 8 MHz */
    PCMSK2 |= _BV(PCINT22);
    PCICR &= (uint8_t)~_BV(PCIE2);
    irq_on = 0;
}

void hal_spi_select(void) { PORTD &= (uint8_t)~_BV(PD7); }

void hal_spi_deselect(void) { PORTD |= _BV(PD7); }

uint8_t hal_spi_transfer(uint8_t out)
{
    SPDR = out;
    while (!(SPSR & _BV(SPIF))) {
    }
    return SPDR;
}

uint8_t hal_can_int_active(void) { return (uint8_t)!(PIND & _BV(PD6)); }

void hal_can_irq_enable(uint8_t on)
{
    irq_on = on;
    hal_can_irq_mask(0);
}

void hal_can_irq_mask(uint8_t masked)
{
    if (masked || !irq_on)
        PCICR &= (uint8_t)~_BV(PCIE2);
    else
        PCICR |= _BV(PCIE2);
}

#if KAPPA_CAN
/* Both edges interrupt; only a low level means work. A frame that lands while the buffers are
 * read keeps INT low without a new edge, hence the loop (bounded: at 500 kbit/s frames come at
 * most every ~0.23 ms, a pass takes ~0.05 ms). A level that went low while the interrupt was
 * masked is picked up by can_link_poll() in the main loop. */
ISR(PCINT2_vect)
{
    for (uint8_t i = 0; i < 4 && hal_can_int_active(); i++)
        can_link_on_interrupt();
}
#endif
