/* hal_twi: blocking I2C master at 400 kHz with a bounded wait per bus event. */
#ifndef HAL_TWI_H
#define HAL_TWI_H

#include <stdint.h>

void hal_twi_init(void);
/* Write reg then n bytes / write reg then read n bytes. Return 0 on success, non-zero on a
 * NACK, bus error or timeout (the bus is released in every case). */
uint8_t hal_twi_write(uint8_t addr7, uint8_t reg, const uint8_t *data, uint8_t n);
uint8_t hal_twi_read(uint8_t addr7, uint8_t reg, uint8_t *data, uint8_t n);

#endif
