/*
 * bench_host.c: host-side entry points next to the generated controller in the SIL shared
 * library (host/sil.py builds both with gcc -O2 -shared -fPIC). Batch evaluation for the
 * equivalence tests and a timing loop inside C, where ctypes' call overhead does not count.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <time.h>

#include "kappa_controller.h"

#define BENCH_HOST_OUTPUTS 9   /* u, u_unc, kappa, estimate[3], state_next[3] */

int kappa_sil_derived_count(void)
{
    return (int)(sizeof(kappa_derived_t) / sizeof(float));
}

/* bytes of kappa_params_t, kappa_derived_t, kappa_state_t, kappa_output_t (which = 0..3), as
 * every back end's SIL library exports them (host/sil.py) */
int kappa_sil_sizes(int which)
{
    switch (which) {
    case 0: return (int)sizeof(kappa_params_t);
    case 1: return (int)sizeof(kappa_derived_t);
    case 2: return (int)sizeof(kappa_state_t);
    default: return (int)sizeof(kappa_output_t);
    }
}

int kappa_sil_param_count(void)
{
    return KAPPA_PARAM_COUNT;
}

uint32_t kappa_sil_spec_hash(void)
{
    return (uint32_t)KAPPA_SPEC_HASH;
}

/* one step from state s on input[5] (y, gyro, r, rd, rdd), written as o[9] */
static void step_into(kappa_state_t *s, const float *input, const kappa_derived_t *d, float *o)
{
    kappa_input_t in;
    kappa_output_t out;
    in.y = input[0];
    in.gyro = input[1];
    in.r = input[2];
    in.rd = input[3];
    in.rdd = input[4];
    o[0] = kappa_step(s, d, &in, &out);
    o[1] = out.u_unc;
    o[2] = kappa_reduction_factor(out.u, out.u_unc, d);
    o[3] = out.xh[0];
    o[4] = out.xh[1];
    o[5] = out.xh[2];
    o[6] = s->xh[0];
    o[7] = s->xh[1];
    o[8] = s->xh[2];
}

/* n independent steps: states[3n], inputs[5n] (y, gyro, r, rd, rdd) -> outputs[9n] */
void kappa_sil_batch(int n, const float *states, const float *inputs, const kappa_derived_t *d,
                     float *outputs)
{
    int k;
    for (k = 0; k < n; k++) {
        kappa_state_t s;
        s.xh[0] = states[3 * k];
        s.xh[1] = states[3 * k + 1];
        s.xh[2] = states[3 * k + 2];
        step_into(&s, inputs + 5 * k, d, outputs + BENCH_HOST_OUTPUTS * k);
    }
}

/* a sequence of n steps from kappa_state_init(y0): inputs[5n] -> outputs[9n] */
void kappa_sil_sequence(int n, float y0, const float *inputs, const kappa_derived_t *d, float *outputs)
{
    kappa_state_t s;
    int k;
    kappa_state_init(&s, y0);
    for (k = 0; k < n; k++) {
        step_into(&s, inputs + 5 * k, d, outputs + BENCH_HOST_OUTPUTS * k);
    }
}

/* mean ns per kappa_step over `steps` calls on the recorded inputs[5n], cycled */
double kappa_sil_time_ns(long steps, int n, const float *inputs, const kappa_derived_t *d)
{
    kappa_state_t s;
    kappa_output_t out;
    struct timespec t0, t1;
    volatile float sink = 0.0f;
    long k;
    int j = 0;
    kappa_state_init(&s, inputs[0]);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < steps; k++) {
        kappa_input_t in;
        in.y = inputs[5 * j];
        in.gyro = inputs[5 * j + 1];
        in.r = inputs[5 * j + 2];
        in.rd = inputs[5 * j + 3];
        in.rdd = inputs[5 * j + 4];
        sink = kappa_step(&s, d, &in, &out);
        if (++j == n) {
            j = 0;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    (void)sink;
    return ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)steps;
}
