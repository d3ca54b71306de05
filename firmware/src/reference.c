/* reference: see reference.h. */
#include "reference.h"

#include <math.h>

#define TWO_PI 6.2831853f

void reference_start(reference_t *g)
{
    g->cycle1 = 0.0f;
    g->cycle2 = 0.0f;
}

static void sine(float amplitude, float w, float cycle, reference_sample_t *acc)
{
    float phase = TWO_PI * cycle;
    float s = sinf(phase), c = cosf(phase);
    acc->r += amplitude * s;
    acc->rd += amplitude * w * c;
    acc->rdd -= amplitude * w * w * s;
}

static float advance(float cycle, float step)
{
    cycle += step;
    if (cycle >= 1.0f)
        cycle -= 1.0f;
    return cycle;
}

void reference_next(reference_t *g, uint8_t mode, float amplitude, float frequency, float ts,
                    reference_sample_t *out)
{
    float w = TWO_PI * frequency;
    out->r = out->rd = out->rdd = 0.0f;
    switch (mode) {
    case 0:
        out->r = amplitude;
        break;
    case 1:
        sine(amplitude, w, g->cycle1, out);
        break;
    case 2:
        sine(0.5f * amplitude, w, g->cycle1, out);
        sine(0.25f * amplitude, REFERENCE_PERIODIC_RATIO * w, g->cycle2, out);
        break;
    default:
        *out = g->streamed;
        break;
    }
    g->cycle1 = advance(g->cycle1, frequency * ts);
    g->cycle2 = advance(g->cycle2, REFERENCE_PERIODIC_RATIO * frequency * ts);
}
