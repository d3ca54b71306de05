/*
 * bench_fixed.c: cycles of the generated fixed-point step on the emulated ATmega328P, and the
 * step's results on the target for the bit-exact check against codegen/fixed/int_model.py.
 *
 * Markers (GPIOR0, data address 0x3E; the simavr harness logs each write with its cycle):
 *   1/2  empty interval (marker overhead)     3/4  kappa_step_q on a recorded input
 *   5/6  kappa_step (float API) on the same   7/8  kappa_param_set of one tunable (set time)
 *   9    done
 * Data (GPIOR1, one byte per write, little-endian): the quantised derived constants (int32
 * each), then per recorded sample the q outputs and the next state (8 x int32), then per check
 * case (state + q inputs from bench_fixed_data.h) the same 8 x int32; then for each parameter
 * set of bench_fixed_data.h the derived constants again and BENCH_RANDOM random cases (state
 * and q inputs drawn uniformly from their boxes by bench_draw, which the host repeats) with
 * the same 8 x int32 each.
 * Timer1 (prescaler 1) brackets each step too; its counts leave through GPIOR2 (uint16, LE).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
#include <string.h>

#include "kappa_controller_fixed.h"
#include "bench_fixed_data.h"

#define MARK(v) (GPIOR0 = (v))

static kappa_params_t params;
static kappa_derived_t derived;
static kappa_q_t step;   /* the integer step's state, Q inputs and Q outputs */
static kappa_state_t state_f;
static kappa_input_t in_f;
static kappa_output_t out_f;
static volatile uint16_t t0, t1;

static void put32(int32_t v)
{
    uint8_t k;
    for (k = 0; k < 4; k++) {
        GPIOR1 = (uint8_t)((uint32_t)v >> (8 * k));
    }
}

static void put_timer(void)
{
    const uint16_t dt = (uint16_t)(t1 - t0);
    GPIOR2 = (uint8_t)(dt & 0xFFu);
    GPIOR2 = (uint8_t)(dt >> 8);
}

static void put_results(void)
{
    int32_t s[3];
    uint8_t k;
    put32(step.out.u);
    put32(step.out.u_unc);
    put32(step.out.xh1);
    put32(step.out.xh2);
    put32(step.out.xh3);
    BENCH_STATE_GET(s, step.s);
    for (k = 0; k < 3; k++) {
        put32(s[k]);
    }
}

/* xorshift32 (Marsaglia), the generator codegen/fixed/avr_bench.py repeats */
static uint32_t bench_seed = 2463534242UL;

static uint32_t bench_next(void)
{
    bench_seed ^= bench_seed << 13;
    bench_seed ^= bench_seed >> 17;
    bench_seed ^= bench_seed << 5;
    return bench_seed;
}

/* uniform in [lo, hi], by rejection: the low bits of the generator under the smallest mask */
static int32_t bench_draw(int32_t lo, int32_t hi)
{
    const uint32_t span = (uint32_t)hi - (uint32_t)lo;
    uint32_t mask = span, r;
    mask |= mask >> 1; mask |= mask >> 2; mask |= mask >> 4; mask |= mask >> 8; mask |= mask >> 16;
    do {
        r = bench_next() & mask;
    } while (r > span);
    return (int32_t)((uint32_t)lo + r);
}

static void random_cases(void)
{
    uint8_t k, j;
    uint16_t i;
    int32_t d[BENCH_DERIVED_COUNT];
    for (k = 0; k < BENCH_RANDOM_SETS; k++) {
        for (j = 0; j < BENCH_SET_SIZE; j++) {
            kappa_param_set(&params, &derived, bench_sets[k][j].id, bench_sets[k][j].value);
        }
        BENCH_DERIVED_GET(d, derived);
        for (j = 0; j < BENCH_DERIVED_COUNT; j++) {
            put32(d[j]);
        }
        for (i = 0; i < BENCH_RANDOM; i++) {
            int32_t s[3];
            int16_t q[5];
            for (j = 0; j < 3; j++) {
                s[j] = bench_draw(bench_random_lo[j], bench_random_hi[j]);
            }
            for (j = 0; j < 5; j++) {
                q[j] = (int16_t)bench_draw(bench_random_lo[3 + j], bench_random_hi[3 + j]);
            }
            BENCH_STATE_PUT(step.s, s);
            memcpy(&step.in, q, sizeof step.in);
            kappa_step_q(&step, &derived);
            put_results();
        }
    }
}

int main(void)
{
    uint16_t i;
    int32_t d[BENCH_DERIVED_COUNT];
    uint8_t k;

    TCCR1A = 0;
    TCCR1B = _BV(CS10);
    kappa_params_init(&params, &derived);
    BENCH_DERIVED_GET(d, derived);
    for (k = 0; k < BENCH_DERIVED_COUNT; k++) {
        put32(d[k]);
    }
    kappa_state_init(&step.s, BENCH_Y0);
    kappa_state_init(&state_f, BENCH_Y0);

    t0 = TCNT1; MARK(1);
    MARK(2); t1 = TCNT1;
    put_timer();

    for (i = 0; i < BENCH_SAMPLES; i++) {
        memcpy_P(&step.in, &bench_inputs_q[i], sizeof step.in);
        memcpy_P(&in_f, &bench_inputs_f[i], sizeof in_f);
        t0 = TCNT1; MARK(3);
        kappa_step_q(&step, &derived);
        MARK(4); t1 = TCNT1;
        put_timer();
        put_results();
        MARK(5);
        kappa_step(&state_f, &derived, &in_f, &out_f);
        MARK(6);
    }
    for (i = 0; i < BENCH_CHECKS; i++) {
        int32_t s[3];
        memcpy_P(s, &bench_check_state[i], sizeof s);
        BENCH_STATE_PUT(step.s, s);
        memcpy_P(&step.in, &bench_check_inputs[i], sizeof step.in);
        kappa_step_q(&step, &derived);
        put_results();
    }
    random_cases();
    MARK(7);
    kappa_param_set(&params, &derived, BENCH_SET_ID, BENCH_SET_VALUE);
    MARK(8);
    MARK(9);
    cli();
    sleep_enable();
    sleep_cpu();
    for (;;) {
    }
}
