/* hal_eeprom: byte access to the 1 KB EEPROM. */
#ifndef HAL_EEPROM_H
#define HAL_EEPROM_H

#include <stdint.h>

#define HAL_EEPROM_SIZE 1024u

void hal_eeprom_read(uint16_t addr, void *dst, uint8_t n);
/* Write only the bytes that differ (each write wears the cell); kicks the watchdog per byte
 * since one write takes about 3.4 ms. */
void hal_eeprom_update(uint16_t addr, const void *src, uint8_t n);

#endif
