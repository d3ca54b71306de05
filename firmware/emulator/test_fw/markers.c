/* Marker test: GPIOR0 = 1, 1000-cycle delay, 2; then 3, 3000-cycle delay, 4; then stop.
 * Each "GPIOR0 = k" is "ldi r24,k; out 0x1e,r24" (1 + 1 cycles). */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>

int main(void)
{
	GPIOR0 = 1;
	__builtin_avr_delay_cycles(1000);
	GPIOR0 = 2;
	GPIOR0 = 3;
	__builtin_avr_delay_cycles(3000);
	GPIOR0 = 4;
	cli();
	sleep_enable();
	sleep_cpu();        /* sleeping with interrupts off: simavr reports cpu_Done */
	for (;;) {}
}
