/* reference: see reference.h. */
#include "reference.h"

#include "sine_table.h"

#define TWO_PI 6.2831853f
#define TURN 4294967296.0f              /* 2^32: one cycle of a phase */

enum { REFERENCE_STEP = 0, REFERENCE_HARMONIC = 1, REFERENCE_PERIODIC = 2 };

/* A phase's top bits pick one of the 4 SINE_TABLE_STEPS steps of a cycle, the next 16 bits
 * the fraction of that step. */
#define STEP_SHIFT (32 - (SINE_TABLE_BITS + 2))
#define FRACTION_SHIFT (STEP_SHIFT - 16)
#define Q29_TO_FLOAT (1.0f / (float)SINE_TABLE_ONE)

static int32_t quarter(uint16_t j)
{
    return hal_flash_read_i32(&SINE_QUARTER[j]);
}

/* sin(2 pi (i + f / 2^16) / (4 SINE_TABLE_STEPS)) in Q29, for i in [0, 4 SINE_TABLE_STEPS):
 * linear between the two table entries around it, the quarter wave mirrored and negated */
static int32_t sine_step(uint16_t i, uint16_t f)
{
    uint16_t j = i % SINE_TABLE_STEPS;
    uint8_t falling = (i / SINE_TABLE_STEPS) & 1u, negative = (i / SINE_TABLE_STEPS) & 2u;
    int32_t a = quarter(falling ? SINE_TABLE_STEPS - j : j);
    int32_t b = quarter(falling ? SINE_TABLE_STEPS - j - 1u : j + 1u);
    int16_t slope = (int16_t)((b - a) >> 8);       /* |b - a| <= 2^29 sin(pi / 256) < 2^23 */
    int32_t s = a + (((int32_t)slope * f) >> 8);   /* a 16 x 16-bit product */
    return negative ? -s : s;
}

/* sin and cos of 2 pi phase / 2^32 in Q29 */
static void sincos_q29(uint32_t phase, int32_t *s, int32_t *c)
{
    uint16_t i = (uint16_t)(phase >> STEP_SHIFT);
    uint16_t f = (uint16_t)(phase >> FRACTION_SHIFT);
    *s = sine_step(i, f);
    *c = sine_step((uint16_t)((i + SINE_TABLE_STEPS) % (4u * SINE_TABLE_STEPS)), f);   /* a quarter on */
}

/* the gains of one sine, on Q29 sin and cos */
static void sine_gains(reference_gains_t *k, float amplitude, float w)
{
    k->r = amplitude * Q29_TO_FLOAT;
    k->rd = amplitude * w * Q29_TO_FLOAT;
    k->rdd = -amplitude * w * w * Q29_TO_FLOAT;
}

static uint32_t phase_step(float cycles_per_sample)
{
    return (uint32_t)(cycles_per_sample * TURN);   /* < 2^32: f <= 5 Hz, ts <= 0.02 s */
}

void reference_configure(reference_t *g, uint8_t mode, float amplitude, float frequency, float ts)
{
    float w = TWO_PI * frequency;
    g->mode = mode;
    g->amplitude = amplitude;
    if (mode == REFERENCE_PERIODIC) {
        sine_gains(&g->gain[0], 0.5f * amplitude, w);
        sine_gains(&g->gain[1], 0.25f * amplitude, REFERENCE_PERIODIC_RATIO * w);
    } else {
        sine_gains(&g->gain[0], amplitude, w);
        sine_gains(&g->gain[1], 0.0f, 0.0f);     /* the harmonic has one sine */
    }
    g->step[0] = phase_step(frequency * ts);
    g->step[1] = phase_step(REFERENCE_PERIODIC_RATIO * frequency * ts);
}

void reference_start(reference_t *g)
{
    g->phase[0] = g->phase[1] = 0;
}

/* r, r', r'' of one sine */
static void sine(const reference_gains_t *k, uint32_t phase, reference_sample_t *out)
{
    int32_t s, c;
    sincos_q29(phase, &s, &c);
    float sf = (float)s, cf = (float)c;
    out->r = k->r * sf;
    out->rd = k->rd * cf;
    out->rdd = k->rdd * sf;
}

void reference_next(reference_t *g, reference_sample_t *out)
{
    reference_sample_t second;
    switch (g->mode) {
    case REFERENCE_STEP:
        out->r = g->amplitude;
        out->rd = out->rdd = 0.0f;
        break;
    case REFERENCE_HARMONIC:
        sine(&g->gain[0], g->phase[0], out);
        break;
    case REFERENCE_PERIODIC:
        sine(&g->gain[0], g->phase[0], out);
        sine(&g->gain[1], g->phase[1], &second);
        out->r += second.r;
        out->rd += second.rd;
        out->rdd += second.rdd;
        break;
    default:
        *out = g->streamed;
        break;
    }
    g->phase[0] += g->step[0];      /* wraps at one cycle */
    g->phase[1] += g->step[1];
}
