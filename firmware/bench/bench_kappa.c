/* bench_kappa.c: bench adapter for the generated float C (kappa_controller.c). */
#include "bench.h"
#include "kappa_controller.h"

static kappa_params_t params;
static kappa_derived_t derived;
static kappa_state_t state;
static kappa_input_t input;
static kappa_output_t output;
static float kappa;

void bench_init(void)
{
    kappa_params_init(&params, &derived);
    kappa_state_init(&state, 0.0f);
}

void bench_step(const bench_input_t *in)
{
    input.y = in->y;
    input.gyro = in->gyro;
    input.r = in->r;
    input.rd = in->rd;
    input.rdd = in->rdd;
    BENCH_BEGIN(BENCH_MARK_STEP_BEGIN);
    kappa_step(&state, &derived, &input, &output);
    BENCH_END(BENCH_MARK_STEP_END);
}

void bench_kappa(void)
{
    BENCH_BEGIN(BENCH_MARK_KAPPA_BEGIN);
    kappa = kappa_reduction_factor(output.u, output.u_unc, &derived);
    BENCH_END(BENCH_MARK_KAPPA_END);
}

void bench_set_state(const float *xh)
{
    state.xh[0] = xh[0];
    state.xh[1] = xh[1];
    state.xh[2] = xh[2];
}

float bench_result(uint8_t i)
{
    switch (i) {
    case 0: return output.u;
    case 1: return output.u_unc;
    case 2: return state.xh[0];
    case 3: return state.xh[1];
    default: return state.xh[2];
    }
}
