/* UART echo: 115200 baud (U2X, UBRR = 16), interrupt-driven RX into a ring,
 * main loop sleeps when idle and sends each byte back with a-z upper-cased. */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include <stdint.h>

static volatile uint8_t ring[64];
static volatile uint8_t head, tail;      /* ISR writes head, main reads tail */

ISR(USART_RX_vect)
{
	uint8_t c = UDR0;
	uint8_t next = (head + 1) & 63;
	if (next != tail) { ring[head] = c; head = next; }
	else GPIOR1 = 0xEE;                  /* overflow: visible in the marker log */
}

static void put(uint8_t c)
{
	while (!(UCSR0A & _BV(UDRE0))) {}
	UDR0 = c;
}

int main(void)
{
	UCSR0A = _BV(U2X0);
	UBRR0 = 16;
	UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  /* 8N1 */
	UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
	set_sleep_mode(SLEEP_MODE_IDLE);
	sei();
	GPIOR0 = 1;                          /* ready */
	for (;;) {
		cli();
		if (head == tail) {
			sleep_enable();
			sei();
			sleep_cpu();
			sleep_disable();
			continue;
		}
		sei();
		uint8_t c = ring[tail];
		tail = (tail + 1) & 63;
		put(c >= 'a' && c <= 'z' ? c - 'a' + 'A' : c);
	}
}
