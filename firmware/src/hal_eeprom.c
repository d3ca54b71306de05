/* hal_eeprom for the ATmega328P (avr-libc eeprom routines). */
#include "hal_eeprom.h"

#include <avr/eeprom.h>
#include <avr/wdt.h>

void hal_eeprom_read(uint16_t addr, void *dst, uint8_t n)
{
    eeprom_read_block(dst, (const void *)(uintptr_t)addr, n);
}

void hal_eeprom_update(uint16_t addr, const void *src, uint8_t n)
{
    const uint8_t *p = (const uint8_t *)src;
    for (uint8_t i = 0; i < n; i++) {
        wdt_reset();
        eeprom_update_byte((uint8_t *)(uintptr_t)(addr + i), p[i]);
    }
    eeprom_busy_wait();
}
