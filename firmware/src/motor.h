/* motor: arm torque -> H-bridge duty through a static DC-motor model.
 *
 *   V = R tau / (G Kt) + [backemf] Kt G omega,   duty = V / Vs   (clamped to +-1)
 *
 * tau [N m] at the arm, G = arm torque / motor torque, Kt [N m/A] (= Ke [V s/rad] in SI),
 * R [ohm], Vs [V], omega [rad/s] the arm rate (the ESO's estimate). */
#ifndef KAPPA_MOTOR_H
#define KAPPA_MOTOR_H

#include <stdint.h>

typedef struct {
    float counts_per_torque;     /* PWM counts per N m: full scale / (Vs G Kt / R) */
    float counts_per_velocity;   /* PWM counts per rad/s, 0 without back-EMF compensation */
    float full_scale;            /* PWM counts for duty 1 */
} motor_model_t;

void motor_configure(motor_model_t *m, float kt, float resistance, float supply, float gear,
                     uint8_t backemf, int16_t full_scale);
/* PWM counts in [-full_scale, full_scale]; 0 for a non-finite torque or velocity. */
int16_t motor_duty(const motor_model_t *m, float torque, float velocity);

#endif
