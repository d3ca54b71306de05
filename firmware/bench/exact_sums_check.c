/*
 * exact_sums_check.c: kappa_add / kappa_sub of the generated float C (exact_sums.c.j2) against
 * avr-libc's a + b and a - b on the emulated ATmega328P, bit for bit, and their cycles.
 *
 *   avr-gcc -mmcu=atmega328p -Os -I GEN exact_sums_check.c -lm   (GEN: the generated sources)
 *
 * 200000 cases from a xorshift32 generator: random bit patterns (NaN, inf, zero and subnormals
 * included), pairs with the same sign and exponent (the fast path), nearly equal and equal pairs,
 * the exponent's edges (24, 25, 254, 255), and opposite signs for the sum's fast path.
 * Output (GPIOR1, little-endian uint32): up to four mismatching (a, b, ours, library)
 * quadruples as they occur, then mismatches, fast-path cases, cases. Markers (GPIOR0): 1/2 empty interval, 3/4 our
 * difference of a 12-bit cancellation, 5/6 the library's, 7/8 ours and 10/11 the library's for
 * operands of different exponents, 9 done.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>

#include "kappa_controller.c"

#define CASES 200000UL
#define MARK(v) (GPIOR0 = (v))

static uint32_t rng = 2463534242UL;
static volatile float va, vb, vr;

static uint32_t next(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

static void put32(uint32_t v)
{
    uint8_t k;
    for (k = 0; k < 4; k++) {
        GPIOR1 = (uint8_t)(v >> (8 * k));
    }
}

typedef union { float f; uint32_t u; } bits_t;

static uint32_t pair_case(uint32_t i, bits_t *a, bits_t *b)
{
    a->u = next();
    b->u = next();
    switch (i % 8u) {
    case 1: case 3: case 5:
        b->u = (a->u & 0xFF800000UL) | (b->u & 0x007FFFFFUL);   /* same sign and exponent */
        break;
    case 2:
        b->u = a->u ^ (next() & 0xFFUL);                          /* nearly equal */
        break;
    case 4:
        b->u = a->u;                                              /* equal */
        break;
    case 6: {
        static const uint8_t edges[] = { 0, 1, 24, 25, 26, 253, 254, 255 };
        const uint32_t e = edges[next() % sizeof edges];
        a->u = (a->u & 0x807FFFFFUL) | (e << 23);
        b->u = (a->u & 0xFF800000UL) | (b->u & 0x007FFFFFUL);
        break;
    }
    default:
        break;                                                    /* any two patterns */
    }
    return i % 2u;                                                /* 0: difference, 1: sum */
}

int main(void)
{
    uint32_t i, mismatches = 0, fast = 0;
    for (i = 0; i < CASES; i++) {
        bits_t a, b, ours, lib;
        const uint32_t sum = pair_case(i, &a, &b);
        if (sum) {
            b.u ^= (i & 2u) ? 0x80000000UL : 0UL;                 /* opposite signs half the time */
            va = a.f; vb = b.f;
            ours.f = kappa_add(va, vb);
            lib.f = va + vb;
        } else {
            va = a.f; vb = b.f;
            ours.f = kappa_sub(va, vb);
            lib.f = va - vb;
        }
        {
            const uint32_t bs = sum ? b.u ^ 0x80000000UL : b.u;   /* the difference actually taken */
            const uint32_t e = (a.u >> 23) & 0xFFUL;
            if (((a.u ^ bs) & 0xFF800000UL) == 0 && e >= 25 && e <= 254) {
                fast++;
            }
        }
        if (ours.u != lib.u && !(ours.f != ours.f && lib.f != lib.f)) {   /* NaN == NaN here */
            if (mismatches < 4) {
                put32(a.u); put32(b.u); put32(ours.u); put32(lib.u);
            }
            mismatches++;
        }
    }
    put32(mismatches);
    put32(fast);
    put32(CASES);

    va = 1.2345678f; vb = 1.2342529f;                             /* 12 bits cancel */
    MARK(1); MARK(2);
    MARK(3); vr = kappa_sub(va, vb); MARK(4);
    MARK(5); vr = va - vb; MARK(6);
    va = 3.0f; vb = 1.25f;                                        /* other exponents: the library */
    MARK(7); vr = kappa_sub(va, vb); MARK(8);
    MARK(10); vr = va - vb; MARK(11);
    MARK(9);
    cli();
    sleep_enable();
    sleep_cpu();
    for (;;) {
    }
}
