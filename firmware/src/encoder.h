/* encoder: x4 quadrature decoding of channels A and B into a signed count. */
#ifndef KAPPA_ENCODER_H
#define KAPPA_ENCODER_H

#include <stdint.h>

void encoder_init(uint8_t pins);          /* pins = B << 1 | A at start-up; count = 0 */
void encoder_on_edge(uint8_t pins);       /* from the pin-change interrupt */
int32_t encoder_count(void);              /* atomic snapshot */
uint16_t encoder_errors(void);            /* transitions with both channels changed (lost edges) */

#endif
