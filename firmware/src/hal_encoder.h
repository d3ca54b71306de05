/* hal_encoder: quadrature channels A on PD2 (INT0) and B on PD3 (INT1), interrupt on every
 * edge; each edge calls encoder_on_edge() (encoder.h) with the pin state (B << 1 | A). */
#ifndef HAL_ENCODER_H
#define HAL_ENCODER_H

#include <stdint.h>

void hal_encoder_init(void);
uint8_t hal_encoder_pins(void);

#endif
