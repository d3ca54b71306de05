/* motor: see motor.h. */
#include "motor.h"

#include <math.h>

#include "float_bits.h"

void motor_configure(motor_model_t *m, float kt, float resistance, float supply, float gear,
                     uint8_t backemf, int16_t full_scale)
{
    m->duty_per_torque = resistance / (gear * kt * supply);
    m->duty_per_velocity = backemf ? kt * gear / supply : 0.0f;
    m->full_scale = full_scale;
}

int16_t motor_duty(const motor_model_t *m, float torque, float velocity)
{
    float duty = m->duty_per_torque * torque + m->duty_per_velocity * velocity;
    if (!finite_f32(duty))
        return 0;
    if (duty > 1.0f)
        duty = 1.0f;
    else if (duty < -1.0f)
        duty = -1.0f;
    return (int16_t)lroundf(duty * (float)m->full_scale);
}
