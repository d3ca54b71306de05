/*
 * bench.h: the cycle benchmark's seam between the common main (bench_main.c) and the
 * controller under test (bench_kappa.c: generated float C; bench_casadi.c: casadi's
 * CodeGenerator output of the same Functions).
 *
 * Cycles are marked by writes to GPIOR0 (data address 0x3E), which the simavr harness logs
 * with the exact cycle (firmware/emulator/harness.c); Timer1 at prescaler 1 counts the same
 * interval inside the firmware as a cross-check. Results leave through GPIOR1 (one byte per
 * write, little-endian floats) and Timer1 counts through GPIOR2 (16-bit, low byte first).
 * Built with -DBENCH_STREAM=1 the cases come from the harness instead (--input FILE, one byte per
 * read of GPIOR1): a uint16 count, then per case the ESO state (3 floats) and the inputs (5),
 * each step from its own state, so any number of recorded or searched cases runs in one ELF.
 */
#ifndef BENCH_H
#define BENCH_H

#include <stdint.h>
#include <avr/io.h>

#define BENCH_MARK_CAL_BEGIN   1   /* empty interval: the marker overhead */
#define BENCH_MARK_CAL_END     2
#define BENCH_MARK_STEP_BEGIN  3   /* one controller step (ESO update + law + clamp) */
#define BENCH_MARK_STEP_END    4
#define BENCH_MARK_KAPPA_BEGIN 5   /* kappa_reduction_factor (eq. 22), reported only */
#define BENCH_MARK_KAPPA_END   6
#define BENCH_MARK_DONE        7

typedef struct {
    float y, gyro, r, rd, rdd;
} bench_input_t;

extern volatile uint16_t bench_t0, bench_t1;

/* Bracket the measured call: Timer1 read outside the GPIOR0 markers, so both intervals hold
 * the same code; the calibration pair (bench_main.c) uses the same macros. */
#define BENCH_BEGIN(mark) do { bench_t0 = TCNT1; GPIOR0 = (mark); } while (0)
#define BENCH_END(mark)   do { GPIOR0 = (mark); bench_t1 = TCNT1; } while (0)

/* implemented by the controller adapter */
void bench_init(void);
void bench_step(const bench_input_t *in);   /* BENCH_BEGIN(STEP); step; BENCH_END(STEP) */
void bench_kappa(void);                     /* BENCH_BEGIN(KAPPA); eq. 22; BENCH_END(KAPPA), or nothing */
float bench_result(uint8_t i);              /* 0: u, 1: u_unc, 2-4: ESO state after the step */
void bench_set_state(const float *xh);      /* the ESO state the next step starts from (BENCH_STREAM) */

#endif /* BENCH_H */
