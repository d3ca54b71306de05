/*
 * bench_fixed_stream.c: cycles of kappa_step_q on cases streamed by the simavr harness
 * (--input FILE, one byte per read of GPIOR1): a uint16 count, then per case the integer ESO
 * state (3 x int32) and the Q inputs (kappa_input_q_t: 5 x int16), all little-endian. Each
 * case is stepped from its own state with the default derived constants.
 *
 * Markers (GPIOR0): 1/2 empty interval, 3/4 kappa_step_q, 9 done. Data (GPIOR1 writes): per
 * case u, u_unc, xh1-3 and the next state (8 x int32), as bench_fixed.c's put_results.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <string.h>

#include "kappa_controller_fixed.h"
#include "bench_fixed_stream.h"

#define MARK(v) (GPIOR0 = (v))

static kappa_params_t params;
static kappa_derived_t derived;
static kappa_q_t step;

static void put32(int32_t v)
{
    uint8_t k;
    for (k = 0; k < 4; k++) {
        GPIOR1 = (uint8_t)((uint32_t)v >> (8 * k));
    }
}

static uint32_t get_bytes(uint8_t n)
{
    uint32_t v = 0;
    uint8_t k;
    for (k = 0; k < n; k++) {
        v |= (uint32_t)GPIOR1 << (8 * k);
    }
    return v;
}

int main(void)
{
    uint16_t i, cases;
    uint8_t k;
    int32_t s[3];
    int16_t q[5];

    kappa_params_init(&params, &derived);
    MARK(1);
    MARK(2);
    cases = (uint16_t)get_bytes(2);
    for (i = 0; i < cases; i++) {
        for (k = 0; k < 3; k++) {
            s[k] = (int32_t)get_bytes(4);
        }
        for (k = 0; k < 5; k++) {
            q[k] = (int16_t)get_bytes(2);
        }
        BENCH_STATE_PUT(step.s, s);
        memcpy(&step.in, q, sizeof step.in);
        MARK(3);
        kappa_step_q(&step, &derived);
        MARK(4);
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
    MARK(9);
    cli();
    sleep_enable();
    sleep_cpu();
    for (;;) {
    }
}
