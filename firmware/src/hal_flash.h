/* hal_flash: constant tables kept in program memory (the ATmega328P has 2 KB of RAM and
 * 32 KB of flash); plain const data elsewhere. */
#ifndef HAL_FLASH_H
#define HAL_FLASH_H

#include <string.h>

#ifdef __AVR__
#include <avr/pgmspace.h>
#define HAL_FLASH PROGMEM
#define hal_flash_read(dst, src, n) memcpy_P((dst), (src), (n))
#else
#define HAL_FLASH
#define hal_flash_read(dst, src, n) memcpy((dst), (src), (n))
#endif

#endif
