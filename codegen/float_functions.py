"""kappa_expf, kappa_sinf, kappa_cosf, kappa_tanhf: the float32 functions of the generated C, the
same bits on the host and the AVR.

Why not libm's: the SIL library (glibc) and the board (avr-libc) would then differ in the last
bits for about half the arguments, and PIL could not match SIL bit for bit.

- exp(-Ts/eps) is the ESO's pole in the setter of the "current" and "zoh" discretisations. With
  libm's expf, after a `param set` fig12 at eps = 0.03 had 2480 of 2501 PIL torques differ from
  SIL. avr-libc's expf is also up to 6.9 UNIT (2^-24 |exp x|) off, beyond the 4 UNIT that the
  error models allow a library function (`codegen.float_c.LIBM_ULPS`,
  `codegen.fixed.error_bound.LIBM_ULPS`).
- cos and sin (the lever arm's gravity term, the pendulum's) and tanh (the pendulum's Coulomb
  friction) are in the model-assisted step. avr-libc's are within the allowance (1.6-1.9 UNIT of
  max(|f|, 1) measured) but not correctly rounded for 44 % of the arguments: in 3 s of fig4
  (h = 0.05) 1251 of 1501 PIL torques differed from SIL.

Each function uses only float + - * / (correctly rounded on both targets; the SIL/PIL tests
compare whole runs bit for bit), int <-> float conversions of integers below 2^24 (exact) and
the exponent and sign bits, so every IEEE 754 binary32 target computes the same result. The
`*_model` functions are the same sequences in numpy float32; tests/test_float_functions.py checks
the C on the host and on the AVR against them bit for bit, and the models against float64.

exp (Cody and Waite, Cephes' polynomial):

    n = nearest integer to x log2(e);  r = (x - n C1) - n C2   (C1 + C2 = ln 2, n C1 exact)
    exp(x) = (1 + r + r^2 P(r)) 2^n     2^n from its exponent bits (n = 128: 2 exp(r) 2^127)

Below EXP_X_MIN: 0 (the result would be within 1 % of FLT_MIN or subnormal; avr-libc has no
subnormals), above EXP_X_MAX: +inf.

sin, cos (Cephes' sinf/cosf): |x| = q pi/2 + r by a three-part pi/4 (two parts below 4 pi, none
below pi/4), |r| <= pi/4, then sin(r) or cos(r) by its polynomial and the quadrant's sign.
Within 2 UNIT of max(|f|, 1) for |x| <= TRIG_X_MAX = 8192 (the three-part reduction's range, as
Cephes); beyond it NaN, which the step's finiteness check turns into zero torque (an angle of
1300 turns is a fault). On the AVR about 35 % slower than avr-libc's (2400 cycles against 1750;
the lever arm's model-assisted step 5737 against 5494).

tanh (Cephes' tanhf): r^3 polynomial below 0.625, 1 - 2 / (exp(2|x|) + 1) with kappa_expf above,
+-1 beyond 44.

Measured over every float32 argument (`python -m codegen.float_functions`, 10 minutes; sin, cos
and tanh take the sign off first, so the negative half mirrors the positive exactly):

    exp   1.368 UNIT of |f|            on [EXP_X_MIN, EXP_X_MAX], 2.2e9 arguments
    sin   1.465 UNIT of max(|f|, 1)    on [0, 8192], 1.2e9
    cos   1.442                        on [0, 8192], 1.2e9
    tanh  1.330                        on [0, 45], 1.1e9 (beyond 44 it is exactly +-1)

ERROR_UNITS (1.5 and 2) is what the tests assert and the C comments state.
"""

from __future__ import annotations

import math

import numpy as np

F32 = np.float32
UNIT = 2.0**-24

# ------------------------------------------------------------------------------------ exp
#: arguments whose exp is a normal float32 (exp(X_MIN) = 1.18e-38 > FLT_MIN) and finite
EXP_X_MIN = -87.33
EXP_X_MAX = 88.72283172607422  # the largest float32 x with exp(x) <= FLT_MAX
LOG2E = 1.4426950408889634
#: ln 2 = LN2_HI + LN2_LO; LN2_HI = 355/512 has 9 significant bits, so n LN2_HI is exact
LN2_HI = 0.693359375
LN2_LO = -2.12194440e-4
#: Cephes' expf polynomial: exp(r) ~ 1 + r + r^2 (P[0] r^5 + ... + P[5]), highest power first
EXP_POLYNOMIAL = (1.9875691500e-4, 1.3981999507e-3, 8.3334519073e-3, 4.1665795894e-2, 1.6666665459e-1,
                  5.0000001201e-1)

# ----------------------------------------------------------------------------- sin, cos
TRIG_X_MAX = 8192.0
FOUR_OVER_PI = 1.27323954473516
#: pi/4 = DP1 + DP2 + DP3 (Cephes); DP1 = 201/256 has 8 bits, so y DP1 is exact for y < 2^16
PIO4_PARTS = (0.78515625, 2.4187564849853515625e-4, 3.77489497744594108e-8)
#: up to this octant (|x| < 4 pi) two parts do: y (DP2 + DP3) rounds to within 2.4e-10, far inside
#: the absolute 6e-8 the error models allow sin and cos; beyond, the three parts
TRIG_TWO_PART_J = 16
PIO4_TAIL = PIO4_PARTS[1] + PIO4_PARTS[2]
#: sin(r) ~ r + r^3 (S[0] r^4 + S[1] r^2 + S[2]); cos(r) ~ 1 - r^2/2 + r^4 (C[0] r^4 + C[1] r^2 + C[2])
SIN_POLYNOMIAL = (-1.9515295891e-4, 8.3321608736e-3, -1.6666654611e-1)
COS_POLYNOMIAL = (2.443315711809948e-5, -1.388731625493765e-3, 4.166664568298827e-2)

# ---------------------------------------------------------------------------------- tanh
TANH_SMALL = 0.625  # below: the polynomial
TANH_ONE = 0.5 * 88.72283905206835  # above: +-1 (exp(2x) overflows)
#: tanh(x) ~ x + x^3 (T[0] x^8 + ... + T[4])
TANH_POLYNOMIAL = (-5.70498872745e-3, 2.06390887954e-2, -5.37397155531e-2, 1.33314422036e-1,
                   -3.33332819422e-1)

#: measured bounds, in UNIT of |f| (exp) or of max(|f|, 1) (sin, cos, tanh, as the error models
#: count them); tests/test_float_functions.py checks them
ERROR_UNITS = {"exp": 1.5, "sin": 2.0, "cos": 2.0, "tanh": 2.0}
#: op kind -> generated function; a function it calls too
HELPERS = {"exp": "kappa_expf", "sin": "kappa_sinf", "cos": "kappa_cosf", "tanh": "kappa_tanhf"}
CALLS = {"kappa_tanhf": ("kappa_expf",), "kappa_sinf": ("kappa_sincosf",), "kappa_cosf": ("kappa_sincosf",)}


def _horner(coefficients, x: np.ndarray) -> np.ndarray:
    p = np.full_like(x, F32(coefficients[0]))
    for c in coefficients[1:]:
        p = p * x + F32(c)
    return p


def expf_model(x: np.ndarray) -> np.ndarray:
    """kappa_expf of float32 `x`, bit for bit (numpy float32 rounds every op as C does)."""
    x = np.asarray(x, dtype=F32)
    with np.errstate(over="ignore", invalid="ignore"):
        t = x * F32(LOG2E)
        n = np.trunc(np.where(np.signbit(x), t - F32(0.5), t + F32(0.5))).astype(np.int16)
        fn = n.astype(F32)
        r = (x - fn * F32(LN2_HI)) - fn * F32(LN2_LO)
        y = (_horner(EXP_POLYNOMIAL, r) * (r * r) + r) + F32(1.0)
        big = n > 127
        y = np.where(big, y * F32(2.0), y)
        e = np.where(big, n - 1, n).astype(np.int32)
        y = y * ((np.clip(e, -126, 127) + 127).astype(np.uint32) << 23).view(F32)
    y = np.where(x > F32(EXP_X_MAX), F32(np.inf), y)
    y = np.where(x < F32(EXP_X_MIN), F32(0.0), y)
    return np.where(np.isnan(x), x, y).astype(F32)


def sincosf_model(x: np.ndarray, cosine: bool) -> np.ndarray:
    """kappa_sincosf: sin(x), or cos(x) with `cosine`, bit for bit."""
    x = np.asarray(x, dtype=F32)
    a = np.abs(x)
    with np.errstate(over="ignore", invalid="ignore"):
        j = (np.where(a <= F32(TRIG_X_MAX), a, F32(0.0)) * F32(FOUR_OVER_PI)).astype(np.int32)
        j = j + (j & 1)                            # to the even octant: |x| = j pi/4 + r
        y = j.astype(F32)
        head = a - y * F32(PIO4_PARTS[0])
        r = np.where(j <= TRIG_TWO_PART_J, head - y * F32(PIO4_TAIL),
                     (head - y * F32(PIO4_PARTS[1])) - y * F32(PIO4_PARTS[2]))
        z = r * r
        sin_r = r + r * (z * _horner(SIN_POLYNOMIAL, z))
        cos_r = F32(1.0) - z * (F32(0.5) - z * _horner(COS_POLYNOMIAL, z))
        quadrant = (j >> 1) + (1 if cosine else 0)
        f = np.where(quadrant & 1, cos_r, sin_r)
        negative = (quadrant & 2) != 0
        if not cosine:
            negative = negative ^ np.signbit(x)
        f = np.where(negative, -f, f)
    f = np.where(a > F32(TRIG_X_MAX), F32(np.nan), f)
    return np.where(np.isnan(x), x, f).astype(F32)


def sinf_model(x: np.ndarray) -> np.ndarray:
    """kappa_sinf, bit for bit."""
    return sincosf_model(x, cosine=False)


def cosf_model(x: np.ndarray) -> np.ndarray:
    """kappa_cosf, bit for bit."""
    return sincosf_model(x, cosine=True)


def tanhf_model(x: np.ndarray) -> np.ndarray:
    """kappa_tanhf, bit for bit."""
    x = np.asarray(x, dtype=F32)
    a = np.abs(x)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        s = x * x
        small = (_horner(TANH_POLYNOMIAL, s) * s) * x + x
        large = F32(1.0) - F32(2.0) / (expf_model(a + a) + F32(1.0))
        large = np.where(np.signbit(x), -large, large)
        f = np.where(a < F32(TANH_SMALL), small, large)
        f = np.where(a > F32(TANH_ONE), np.where(np.signbit(x), F32(-1.0), F32(1.0)), f)
    return np.where(np.isnan(x), x, f).astype(F32)


MODELS = {"exp": expf_model, "sin": sinf_model, "cos": cosf_model, "tanh": tanhf_model}
EXACT = {"exp": np.exp, "sin": np.sin, "cos": np.cos, "tanh": np.tanh}


def error_scale(kind: str, exact: np.ndarray) -> np.ndarray:
    """What an error is measured against, as the error models count it: |f| for exp (relative),
    max(|f|, 1) for sin, cos and tanh."""
    return np.abs(exact) if kind == "exp" else np.maximum(np.abs(exact), 1.0)


def error_units(kind: str, x: np.ndarray) -> np.ndarray:
    """|model(x) - f(x)| in UNIT of error_scale, f in float64 (1e-16 relative)."""
    x = np.asarray(x, dtype=F32)
    exact = EXACT[kind](x.astype(np.float64))
    return np.abs(MODELS[kind](x).astype(np.float64) - exact) / (error_scale(kind, exact) * UNIT)


def floats_between(lo: float, hi: float, stride: int = 1, chunk: int = 1 << 24):
    """Every `stride`-th float32 in [lo, hi], in chunks, walking the bit patterns (a negative
    float's pattern grows with its magnitude, so each sign is one run of patterns)."""
    def bits(v: float) -> int:
        return int(F32(v).view(np.uint32))

    runs = []
    if lo < 0:
        runs.append((bits(min(hi, -0.0)), bits(lo)))
    if hi >= 0:
        runs.append((bits(max(lo, 0.0)), bits(hi)))
    for first, last in runs:
        for start in range(first, last + 1, chunk * stride):
            yield np.arange(start, min(start + chunk * stride, last + 1), stride, dtype=np.uint32).view(F32)


def max_error_units(kind: str, lo: float, hi: float, stride: int = 1) -> tuple[float, float, int]:
    """(largest error in UNIT, the argument where it is, how many arguments) over [lo, hi]."""
    worst, where, count = 0.0, math.nan, 0
    for x in floats_between(lo, hi, stride):
        e = error_units(kind, x)
        k = int(np.argmax(e))
        if e[k] > worst:
            worst, where = float(e[k]), float(x[k])
        count += len(x)
    return worst, where, count


def needed(helpers) -> list[str]:
    """The generated functions `helpers` need, callees first (the order the template defines them)."""
    out = set(helpers)
    for h in list(out):
        out.update(CALLS.get(h, ()))
    order = ("kappa_expf", "kappa_sincosf", "kappa_sinf", "kappa_cosf", "kappa_tanhf")
    return [h for h in order if h in out]


def horner(result: str, coefficients, x: str) -> list[str]:
    """C lines computing `result` = the polynomial in `x` by Horner's rule, as `_horner` does."""
    from codegen.float_c import c_float

    lines = [f"float {result} = {c_float(coefficients[0])};"]
    return lines + [f"{result} = {result} * {x} + {c_float(c)};" for c in coefficients[1:]]


def template_context(helpers) -> dict:
    """What codegen/templates/kappa_functions.c.j2 renders: the functions and their constants."""
    from codegen.float_c import c_float

    def bits(v: float) -> str:
        return f"0x{int(F32(v).view(np.uint32)):08X}UL"

    return {
        "float_functions": needed(helpers), "error_units": ERROR_UNITS,
        "exp_x_min": c_float(EXP_X_MIN), "exp_x_max": c_float(EXP_X_MAX), "exp_x_min_bits": bits(EXP_X_MIN),
        "exp_x_max_bits": bits(EXP_X_MAX), "exp_log2e": c_float(LOG2E), "exp_ln2_hi": c_float(LN2_HI),
        "exp_ln2_lo": c_float(LN2_LO), "exp_horner": horner("p", EXP_POLYNOMIAL, "r"),
        "trig_x_max": c_float(TRIG_X_MAX), "trig_x_max_bits": bits(TRIG_X_MAX),
        "four_over_pi": c_float(FOUR_OVER_PI), "pio4_parts": [c_float(v) for v in PIO4_PARTS],
        "pio4_tail": c_float(PIO4_TAIL), "trig_two_part_j": TRIG_TWO_PART_J,
        "sin_horner": horner("p", SIN_POLYNOMIAL, "z"), "cos_horner": horner("p", COS_POLYNOMIAL, "z"),
        "tanh_small": c_float(TANH_SMALL), "tanh_small_bits": bits(TANH_SMALL), "tanh_one": c_float(TANH_ONE),
        "tanh_one_bits": bits(TANH_ONE), "tanh_horner": horner("p", TANH_POLYNOMIAL, "s"),
    }


if __name__ == "__main__":   # the exhaustive checks behind the docstring's figures
    for kind, lo, hi in (("exp", EXP_X_MIN, EXP_X_MAX), ("sin", 0.0, TRIG_X_MAX), ("cos", 0.0, TRIG_X_MAX),
                         ("tanh", 0.0, 45.0)):
        worst, where, count = max_error_units(kind, lo, hi)
        print(f"kappa_{kind}f: at most {worst:.3f} UNIT over {count} float32 arguments in [{lo}, {hi}],"
              f" at x = {where!r}")
