/* motor: arm torque <-> H-bridge duty through a static DC-motor model (sim/motor.py is the same
 * model on the host: the plant of sim, SIL and the emulated board, and this inversion).
 *
 *   V = R tau / (G Kt) + [backemf] Kt G omega,   duty = V / Vs   (clipped to the duty limit)
 *   tau = G Kt (duty Vs - Kt G omega) / R                       (what the motor delivers)
 *
 * tau [N m] at the arm, G = arm torque / motor torque, Kt [N m/A] (= Ke [V s/rad] in SI),
 * R [ohm], Vs [V], omega [rad/s] the arm rate (the ESO's estimate). Duty 1 is `counts_per_duty`
 * PWM counts (HAL_PWM_PERIOD), the duty limit `max_counts` (HAL_PWM_PERIOD - 1). */
#ifndef KAPPA_MOTOR_H
#define KAPPA_MOTOR_H

#include <stdint.h>

typedef struct {
    float counts_per_torque;       /* PWM counts per N m: counts_per_duty R / (G Kt Vs) */
    float counts_per_velocity;     /* PWM counts per rad/s of compensation, 0 without back-EMF compensation */
    float emf_counts_per_velocity; /* PWM counts per rad/s the back-EMF takes: counts_per_duty Kt G / Vs */
    float torque_per_count;        /* 1 / counts_per_torque [N m] */
    float max_counts;              /* PWM counts at the duty limit */
} motor_model_t;

void motor_configure(motor_model_t *m, float kt, float resistance, float supply, float gear,
                     uint8_t backemf, int16_t counts_per_duty, int16_t max_counts);
/* [lo, hi] [N m]: the torques whose duty at rate `velocity` stays inside the limit */
void motor_torque_range(const motor_model_t *m, float velocity, float *lo, float *hi);
/* PWM counts in [-max_counts, max_counts]; 0 for a non-finite torque or velocity. *clipped is set
 * to 1 when the duty limit cut the request, else 0. */
int16_t motor_duty(const motor_model_t *m, float torque, float velocity, uint8_t *clipped);
/* the torque [N m] the motor delivers at `counts` and rate `velocity` (the back-EMF always acts) */
float motor_delivered(const motor_model_t *m, int16_t counts, float velocity);

#endif
