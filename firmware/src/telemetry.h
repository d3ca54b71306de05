/* telemetry: the record TELEMETRY carries, in the wire order of the manifest's `telemetry`
 * fields (codegen/manifest.py telemetry_fields); the host decodes it from the manifest, and
 * tests/test_firmware_loop.py checks this layout against it. */
#ifndef KAPPA_TELEMETRY_H
#define KAPPA_TELEMETRY_H

#include <stdint.h>

typedef struct __attribute__((packed)) {
    uint32_t t_ms;          /* [ms] control periods since boot times the period */
    float y;                /* measured position */
    float r;                /* reference position */
    float u;                /* applied torque (eq. 21) */
    float u_unc;            /* unconstrained torque (eq. 12) */
    float kappa;            /* reduction factor (eq. 22) */
    float xh1, xh2, xh3;    /* ESO estimate */
    uint16_t step_cycles;   /* [cycles] of the last kappa_step */
    uint16_t overruns;      /* control periods missed since boot */
} telemetry_record_t;

#define TELEMETRY_FIELD_COUNT 11

#endif
