/* reference: the on-board reference generator (mode = the spec's reference_mode tunable).
 *
 *   0 step       r = A                                   (from t = 0 on)
 *   1 harmonic   r = A sin(w t)                          w = 2 pi f
 *   2 periodic   r = A (0.5 sin(w t) + 0.25 sin(2.5 w t)) (A = 1, f = 0.2 Hz is the default
 *                                                        periodic path of sim/references.py)
 *   3 streamed   r, r', r'' as last received (REFERENCE message)
 *
 * with exact r' and r''. Phases are kept as fractions of a cycle in [0, 1), so precision does
 * not decay with run time. */
#ifndef KAPPA_REFERENCE_H
#define KAPPA_REFERENCE_H

#include <stdint.h>

typedef struct {
    float r, rd, rdd;   /* [rad], [rad/s], [rad/s^2] */
} reference_sample_t;

typedef struct {
    float cycle1, cycle2;         /* phase of the two sines in cycles, [0, 1) */
    reference_sample_t streamed;
} reference_t;

#define REFERENCE_PERIODIC_RATIO 2.5f

void reference_start(reference_t *g);   /* t = 0; keeps the streamed sample */
/* The sample at the current time, then advance by ts. */
void reference_next(reference_t *g, uint8_t mode, float amplitude, float frequency, float ts,
                    reference_sample_t *out);

#endif
