/* hal_pwm: H-bridge drive. Timer1 fast PWM at F_CPU / HAL_PWM_PERIOD (20 kHz) on OC1A
 * (PB1, Arduino D9); direction on PB0 (D8, IN1) and PB2 (D10, IN2). All three on port B, so
 * driving the motor never writes port D, where the encoder inputs are. */
#ifndef HAL_PWM_H
#define HAL_PWM_H

#include <stdint.h>

#define HAL_PWM_PERIOD 800u    /* Timer1 counts per PWM period (TOP + 1) */

void hal_pwm_init(void);
/* duty in [-(HAL_PWM_PERIOD - 1), HAL_PWM_PERIOD - 1]: sign selects the direction pins,
 * 0 switches the output off (OC1A disconnected and low, both direction pins low). */
void hal_pwm_set(int16_t duty);

#endif
