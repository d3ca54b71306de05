/*
 * bench_casadi.c: bench adapter for casadi's CodeGenerator output (casadi_real=float,
 * casadi_int=int) of the same Functions, in one of two shapes:
 *   BENCH_CASADI_COMPOSED=1: kappa_casadi_step(state, y, gyro, r, rd, rdd, tunables), the step
 *     with the derived constants computed inside it (what casadi generates for the controller
 *     as one Function, the baseline);
 *   BENCH_CASADI_COMPOSED=0: kappa_casadi_derived(tunables) once at start, then
 *     kappa_casadi_step(state, y, gyro, r, rd, rdd, derived), the same split as the float C.
 * Both return (u, state_next, u_unc, estimate).
 */
#include <avr/pgmspace.h>
#include <string.h>

#include "bench.h"
#include "bench_inputs.h"
#include "kappa_casadi.h"

#ifndef BENCH_CASADI_COMPOSED
#define BENCH_CASADI_COMPOSED 1
#endif

static float tunables[BENCH_TUNABLE_COUNT];
static float derived[BENCH_DERIVED_COUNT];
static float state[3], state_next[3], estimate[3];
static float y, gyro, r, rd, rdd, u, u_unc;
static const float *arg[BENCH_CASADI_SZ_ARG];
static float *res[BENCH_CASADI_SZ_RES];
static int iw[BENCH_CASADI_SZ_IW + 1];
static float w[BENCH_CASADI_SZ_W + 1];

void bench_init(void)
{
    memcpy_P(tunables, bench_tunables, sizeof tunables);
#if !BENCH_CASADI_COMPOSED
    arg[0] = tunables;
    res[0] = derived;
    kappa_casadi_derived(arg, res, iw, w, 0);
#endif
    state[0] = 0.0f;
    state[1] = 0.0f;
    state[2] = 0.0f;
    arg[0] = state; arg[1] = &y; arg[2] = &gyro; arg[3] = &r; arg[4] = &rd; arg[5] = &rdd;
    arg[6] = BENCH_CASADI_COMPOSED ? tunables : derived;
    res[0] = &u; res[1] = state_next; res[2] = &u_unc; res[3] = estimate;
}

void bench_step(const bench_input_t *in)
{
    y = in->y;
    gyro = in->gyro;
    r = in->r;
    rd = in->rd;
    rdd = in->rdd;
    BENCH_BEGIN(BENCH_MARK_STEP_BEGIN);
    kappa_casadi_step(arg, res, iw, w, 0);
    BENCH_END(BENCH_MARK_STEP_END);
    memcpy(state, state_next, sizeof state);
}

void bench_kappa(void)
{
}

void bench_set_state(const float *xh)
{
    memcpy(state, xh, sizeof state);
}

float bench_result(uint8_t i)
{
    switch (i) {
    case 0: return u;
    case 1: return u_unc;
    default: return state[i - 2];
    }
}
