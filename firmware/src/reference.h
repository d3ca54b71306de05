/* reference: the on-board reference generator (mode = the spec's reference_mode tunable).
 *
 *   0 step       r = A                                   (from t = 0 on)
 *   1 harmonic   r = A sin(w t)                          w = 2 pi f
 *   2 periodic   r = A (0.5 sin(w t) + 0.25 sin(2.5 w t)) (A = 1, f = 0.2 Hz is the default
 *                                                        periodic path of sim/references.py)
 *   3 streamed   r, r', r'' as last received (REFERENCE message)
 *
 * with r' and r'' from their closed forms. A phase is a uint32 fraction of a cycle (2^32 = one
 * cycle), advanced by a whole step each sample: it wraps exactly, so precision does not decay
 * with run time.
 * sin and cos come from a quarter-wave table (sine_table.h, 512 steps a cycle) interpolated
 * linearly in integers, within 2e-5: two table reads and a 16 x 16-bit product each, where
 * avr-libc's sinf and cosf take about 2800 cycles apiece, so that the periodic path and the
 * step fit a 1 kHz period (the periodic path: about 2600 cycles a sample, against 11500). */
#ifndef KAPPA_REFERENCE_H
#define KAPPA_REFERENCE_H

#include <stdint.h>

typedef struct {
    float r, rd, rdd;   /* [rad], [rad/s], [rad/s^2] */
} reference_sample_t;

typedef struct {
    float r, rd, rdd;   /* r += r * sin, rd += rd * cos, rdd += rdd * sin: A, A w, -A w^2 (per Q29) */
} reference_gains_t;

typedef struct {
    uint8_t mode;
    float amplitude;
    uint32_t phase[2], step[2];   /* the two sines: phase now, advance per sample */
    reference_gains_t gain[2];
    reference_sample_t streamed;
} reference_t;

#define REFERENCE_PERIODIC_RATIO 2.5f

/* mode, A [rad], f [Hz] and the sample time ts [s]: on every change of one (not per sample) */
void reference_configure(reference_t *g, uint8_t mode, float amplitude, float frequency, float ts);
void reference_start(reference_t *g);   /* t = 0; keeps the streamed sample */
/* The sample at the current time, then advance by one sample time. */
void reference_next(reference_t *g, reference_sample_t *out);

#endif
