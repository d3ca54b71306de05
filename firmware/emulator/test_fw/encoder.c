/* Encoder test: PD2/PD3 (INT0/INT1, any edge) decoded in quadrature into a signed
 * counter. Once no edge has arrived for two 50000-cycle windows, the count is
 * reported as GPIOR1 (low byte), GPIOR2 (high byte), then GPIOR0 = 2. */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <stdint.h>

static volatile int16_t count;
static volatile uint8_t edges;
static uint8_t last;                     /* previous B:A state */

static void step(void)
{
	/* quadrature table: index = last<<2 | now, value = -1, 0, +1 */
	static const int8_t table[16] = { 0, 1, -1, 0, -1, 0, 0, 1, 1, 0, 0, -1, 0, -1, 1, 0 };
	uint8_t now = (PIND >> 2) & 3;
	count += table[(last << 2) | now];
	last = now;
	edges = 1;
}

ISR(INT0_vect) { step(); }
ISR(INT1_vect) { step(); }

int main(void)
{
	DDRD &= ~(_BV(PD2) | _BV(PD3));
	last = (PIND >> 2) & 3;
	EICRA = _BV(ISC00) | _BV(ISC10);      /* any logical change on INT0 and INT1 */
	EIMSK = _BV(INT0) | _BV(INT1);
	TCCR1B = _BV(CS10);                   /* timer1 at clk/1 for the idle timeout */
	sei();
	GPIOR0 = 1;
	uint16_t quiet = 0;
	for (;;) {
		TCNT1 = 0;
		while (TCNT1 < 50000) {}
		if (edges) { edges = 0; quiet = 0; continue; }
		if (++quiet == 2) {
			cli();
			int16_t c = count;
			GPIOR1 = (uint8_t)c;
			GPIOR2 = (uint8_t)((uint16_t)c >> 8);
			GPIOR0 = 2;
			sei();
		}
	}
}
