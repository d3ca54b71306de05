/* Watchdog test: a boot counter (uint16 at EEPROM 0, erased 0xFFFF = 0) is incremented
 * at every boot; GPIOR1 = count (low byte), GPIOR2 = MCUSR at boot; then the WDT is
 * enabled at 15 ms and the code hangs, so the watchdog resets the chip again. */
#include <avr/io.h>
#include <avr/eeprom.h>
#include <avr/wdt.h>
#include <stdint.h>

int main(void)
{
	uint8_t mcusr = MCUSR;
	MCUSR = 0;
	wdt_disable();                       /* after a WDT reset WDE is forced on */
	uint16_t n = eeprom_read_word((uint16_t *)0);
	if (n == 0xFFFF) n = 0;
	n++;
	eeprom_write_word((uint16_t *)0, n);
	GPIOR2 = mcusr;
	GPIOR1 = (uint8_t)n;
	wdt_enable(WDTO_15MS);
	for (;;) {}                          /* hang: no wdt_reset() */
}
