/* hal_flash: constant tables kept in program memory (the ATmega328P has 2 KB of RAM and
 * 32 KB of flash); plain const data elsewhere. */
#ifndef HAL_FLASH_H
#define HAL_FLASH_H

#include <stdint.h>
#include <string.h>

#ifdef __AVR__
#include <avr/pgmspace.h>
#define HAL_FLASH PROGMEM
#define hal_flash_read(dst, src, n) memcpy_P((dst), (src), (n))
/* one int32 from flash: four LPM, where memcpy_P's loop costs some 150 cycles more a call */
#define hal_flash_read_i32(src) ((int32_t)pgm_read_dword(src))
#else
#define HAL_FLASH
#define hal_flash_read(dst, src, n) memcpy((dst), (src), (n))
#define hal_flash_read_i32(src) (*(const int32_t *)(src))
#endif

#endif
