/* float_bits: tests on a float's IEEE 754 bits, for the control period, where avr-libc's
 * isfinite takes about 100 cycles a call and the period checks ten values. */
#ifndef KAPPA_FLOAT_BITS_H
#define KAPPA_FLOAT_BITS_H

#include <stdint.h>

/* false for NaN and +-inf: the exponent bits are all ones (binary32) */
static inline uint8_t finite_f32(float x)
{
    union { float f; uint32_t u; } bits;
    bits.f = x;
    return (uint8_t)((((uint16_t)(bits.u >> 16)) & 0x7F80u) != 0x7F80u);
}

/* binary32 values as integers in the same order (-0 just below +0; NaN beyond the infinities):
 * a comparison in a few integer instructions instead of a soft-float compare */
static inline int32_t order_f32(float x)
{
    union { float f; int32_t i; } bits;
    bits.f = x;
    return (bits.i >= 0) ? bits.i : (int32_t)(INT32_MIN - bits.i);
}

#endif
