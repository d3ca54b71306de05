/*
 * bench_main.c: runs the controller step on recorded inputs (bench_inputs.h) and marks the
 * cycles of each call; the same main for every controller adapter. See bench.h.
 */
#include <avr/interrupt.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
#include <string.h>

#include "bench.h"
#include "bench_inputs.h"

volatile uint16_t bench_t0, bench_t1;

static void put_byte(volatile uint8_t *reg, uint8_t value)
{
    *reg = value;
}

static void put_float(float x)
{
    uint8_t bytes[4];
    uint8_t k;
    memcpy(bytes, &x, 4);
    for (k = 0; k < 4; k++) {
        put_byte(&GPIOR1, bytes[k]);
    }
}

static void put_timer(void)
{
    uint16_t dt = (uint16_t)(bench_t1 - bench_t0);
    put_byte(&GPIOR2, (uint8_t)(dt & 0xFFu));
    put_byte(&GPIOR2, (uint8_t)(dt >> 8));
}

#if BENCH_STREAM
static float get_float(void)
{
    uint8_t bytes[4];
    uint8_t k;
    float x;
    for (k = 0; k < 4; k++) {
        bytes[k] = GPIOR1;   /* the harness's --input file, a byte per read */
    }
    memcpy(&x, bytes, 4);
    return x;
}
#endif

int main(void)
{
    bench_input_t in;
    uint8_t k;
#if BENCH_STREAM
    uint16_t i, samples;
    float xh[3];
#else
    uint8_t i;
#endif

    TCCR1A = 0;
    TCCR1B = _BV(CS10);   /* Timer1 at the CPU clock */
    bench_init();

    BENCH_BEGIN(BENCH_MARK_CAL_BEGIN);
    BENCH_END(BENCH_MARK_CAL_END);
    put_timer();

#if BENCH_STREAM
    samples = GPIOR1;
    samples |= (uint16_t)GPIOR1 << 8;
    for (i = 0; i < samples; i++) {
        for (k = 0; k < 3; k++) {
            xh[k] = get_float();
        }
        bench_set_state(xh);
        in.y = get_float();
        in.gyro = get_float();
        in.r = get_float();
        in.rd = get_float();
        in.rdd = get_float();
#else
    for (i = 0; i < BENCH_SAMPLES; i++) {
        memcpy_P(&in, &bench_inputs[i], sizeof in);
#endif
        bench_step(&in);
        put_timer();
        bench_kappa();
        for (k = 0; k < 5; k++) {
            put_float(bench_result(k));
        }
    }
    GPIOR0 = BENCH_MARK_DONE;
    cli();
    sleep_enable();
    sleep_cpu();   /* sleeping with interrupts off: the harness stops (cpu_Done) */
    for (;;) {
    }
}
