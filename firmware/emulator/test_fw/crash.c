/* Crash test: jump into erased flash (0xFFFF words); simavr stops with cpu_Crashed. */
#include <avr/io.h>

int main(void)
{
	GPIOR0 = 1;
	((void (*)(void))0x3000)();
	for (;;) {}
}
