/* motor: see motor.h. */
#include "motor.h"

#include <math.h>

#include "float_bits.h"

void motor_configure(motor_model_t *m, float kt, float resistance, float supply, float gear,
                     uint8_t backemf, int16_t counts_per_duty, int16_t max_counts)
{
    float per_duty = (float)counts_per_duty;
    m->max_counts = (float)max_counts;
    m->counts_per_torque = per_duty * resistance / (gear * kt * supply);
    m->emf_counts_per_velocity = per_duty * kt * gear / supply;
    m->counts_per_velocity = backemf ? m->emf_counts_per_velocity : 0.0f;
    m->torque_per_count = 1.0f / m->counts_per_torque;
}

void motor_torque_range(const motor_model_t *m, float velocity, float *lo, float *hi)
{
    float c = m->counts_per_velocity * velocity;
    *hi = (m->max_counts - c) * m->torque_per_count;
    *lo = (-m->max_counts - c) * m->torque_per_count;
}

/* The duty scaled to counts before the clamp: two products and one rounding a period, where
 * scaling the clamped duty cost a product and a conversion more (about 200 cycles). */
int16_t motor_duty(const motor_model_t *m, float torque, float velocity, uint8_t *clipped)
{
    float counts = m->counts_per_torque * torque + m->counts_per_velocity * velocity;
    *clipped = 0;
    if (!finite_f32(counts))
        return 0;
    if (counts > m->max_counts) {
        *clipped = (uint8_t)(counts > m->max_counts + 0.5f);
        counts = m->max_counts;
    } else if (counts < -m->max_counts) {
        *clipped = (uint8_t)(counts < -m->max_counts - 0.5f);
        counts = -m->max_counts;
    }
    return (int16_t)lroundf(counts);
}

float motor_delivered(const motor_model_t *m, int16_t counts, float velocity)
{
    return ((float)counts - m->emf_counts_per_velocity * velocity) * m->torque_per_count;
}
