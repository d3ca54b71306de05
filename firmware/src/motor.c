/* motor: see motor.h. */
#include "motor.h"

#include <math.h>

#include "float_bits.h"

void motor_configure(motor_model_t *m, float kt, float resistance, float supply, float gear,
                     uint8_t backemf, int16_t full_scale)
{
    m->full_scale = (float)full_scale;
    m->counts_per_torque = m->full_scale * resistance / (gear * kt * supply);
    m->counts_per_velocity = backemf ? m->full_scale * kt * gear / supply : 0.0f;
}

/* The duty scaled to counts before the clamp: two products and one rounding a period, where
 * scaling the clamped duty cost a product and a conversion more (about 200 cycles). */
int16_t motor_duty(const motor_model_t *m, float torque, float velocity)
{
    float counts = m->counts_per_torque * torque + m->counts_per_velocity * velocity;
    if (!finite_f32(counts))
        return 0;
    if (counts > m->full_scale)
        counts = m->full_scale;
    else if (counts < -m->full_scale)
        counts = -m->full_scale;
    return (int16_t)lroundf(counts);
}
