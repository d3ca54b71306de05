"""kappa_expf, kappa_sinf, kappa_cosf, kappa_tanhf, kappa_logf, kappa_atanf, kappa_sinhf,
kappa_coshf, kappa_asinf, kappa_acosf: the float32 functions of the generated C, the same bits on
the host and the AVR.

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

log, atan, sinh, cosh, asin, acos (Cephes' logf, atanf, sinhf, coshf, asinf, acosf) are there
for user specs whose model calls them (tests/specs/every_function.py; PIL = SIL in
tests/test_pil.py). On [-4, 4] avr-libc's are not correctly rounded for 13 to 55 % of the
arguments (so glibc's give other bits), and its logf, sinhf and coshf are up to 4.5, 7.5 and
7.3 UNIT off, beyond the error models' 4. log splits x = m 2^e (t = m - 1
exact); atan reduces by pi/4 and pi/2 above tan(pi/8) and tan(3 pi/8); sinh is a polynomial up
to |x| = 1 and (e - 1/e)/2 beyond, cosh (e + 1/e)/2, both (e^(|x|/2) / 2) e^(|x|/2) where e^|x|
overflows (up to 89.4); asin is a polynomial up to 1/2 and pi/2 - 2 asin(sqrt((1 - |x|)/2))
beyond (sqrtf: correctly rounded on both targets, as IEEE 754 requires; avr-libc's was on all
5998 arguments checked); acos is built from asin. Below |x| = 2^-12 atan, sinh and
asin return x. tan, atan2 and pow stay libm's: a float32 tan within 4 UNIT of its value near
its poles needs a more exact argument reduction than the three- or four-part one (measured 4.1
UNIT at x = 6909.4 with four parts).

Measured over every float32 argument (`python -m kappa.codegen.float_functions`, about 40 minutes;
sin, cos, tanh, atan, sinh, cosh and asin take the sign off first, so the negative half mirrors
the positive exactly; log below 1e-37 was not swept):

    exp   1.368 UNIT of |f|            on [EXP_X_MIN, EXP_X_MAX], 2.2e9 arguments
    sin   1.465 UNIT of max(|f|, 1)    on [0, 8192], 1.2e9
    cos   1.442                        on [0, 8192], 1.2e9
    tanh  1.330                        on [0, 45], 1.1e9 (beyond 44 it is exactly +-1)
    log   1.362 UNIT of |f|            on [1e-37, 3.4e38], 2.1e9
    atan  1.976 UNIT of max(|f|, 1)    on [0, 3.4e38], 2.1e9
    sinh  2.957 UNIT of |f|            on [0, 89.5], 1.1e9 (the largest beyond e^|x|'s overflow)
    cosh  2.957 UNIT of |f|            on [0, 89.5], 1.1e9
    asin  2.739 UNIT of max(|f|, 1)    on [0, 1], 1.1e9
    acos  2.441 UNIT of max(|f|, 1)    on [-1, 1], 2.1e9

ERROR_UNITS (1.5 to 3) is what the tests assert and the C comments state; every one is inside
the error models' LIBM_ULPS (4).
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

# ------------------------------------------------- log, atan, sinh, cosh, asin, acos (Cephes)
TINY = 2.0**-12  # below: atan, sinh, asin return x (f(x) = x (1 + O(x^2)), within 2^-24 / 3)
SQRTHF = 0.707106781186547524  # log: the mantissa m in [0.5, 1) is taken as 2m below it
#: log(1 + t) ~ t - t^2/2 + t^3 (L[0] t^8 + ... + L[8])
LOG_POLYNOMIAL = (7.0376836292e-2, -1.1514610310e-1, 1.1676998740e-1, -1.2420140846e-1, 1.4249322787e-1,
                  -1.6668057665e-1, 2.0000714765e-1, -2.4999993993e-1, 3.3333331174e-1)
PI = 3.141592653589793
PIO2 = 1.5707963267948966
PIO4 = 0.7853981633974483
ATAN_T3P8 = 2.414213562373095  # tan(3 pi/8): above, atan(x) = pi/2 + atan(-1/x)
ATAN_TP8 = 0.4142135623730950  # tan(pi/8): above, atan(x) = pi/4 + atan((x - 1)/(x + 1))
#: atan(t) ~ t + t^3 (A[0] t^6 + ... + A[3])
ATAN_POLYNOMIAL = (8.05374449538e-2, -1.38776856032e-1, 1.99777106478e-1, -3.33329491539e-1)
#: sinh(x) ~ x + x^3 (S[0] x^4 + S[1] x^2 + S[2]) for |x| <= 1
SINH_POLYNOMIAL = (2.03721912945e-4, 8.33028376239e-3, 1.66667160211e-1)
#: asin(s) ~ s + s z (P[0] z^4 + ... + P[4]), z = s^2 (|x| <= 1/2) or (1 - |x|)/2 with s = sqrt(z)
ASIN_POLYNOMIAL = (4.2163199048e-2, 2.4181311049e-2, 4.5470025998e-2, 7.4953002686e-2, 1.6666752422e-1)

#: measured bounds, in UNIT of |f| (exp, log, sinh, cosh) or of max(|f|, 1) (the others), as the
#: error models count them; tests/test_float_functions.py checks them
ERROR_UNITS = {"exp": 1.5, "sin": 2.0, "cos": 2.0, "tanh": 2.0, "log": 1.5, "atan": 2.0, "sinh": 3.0, "cosh": 3.0,
               "asin": 3.0, "acos": 2.5}
RELATIVE = ("exp", "log", "sinh", "cosh")  # error_scale |f|
#: op kind -> generated function; the generated functions it calls; the libm functions it calls
#: (sqrtf only: correctly rounded on both targets, as IEEE 754 requires of it)
HELPERS = {"exp": "kappa_expf", "sin": "kappa_sinf", "cos": "kappa_cosf", "tanh": "kappa_tanhf",
           "log": "kappa_logf", "atan": "kappa_atanf", "sinh": "kappa_sinhf", "cosh": "kappa_coshf",
           "asin": "kappa_asinf", "acos": "kappa_acosf"}
CALLS = {"kappa_tanhf": ("kappa_expf",), "kappa_sinf": ("kappa_sincosf",), "kappa_cosf": ("kappa_sincosf",),
         "kappa_sinhf": ("kappa_expf",), "kappa_coshf": ("kappa_expf",), "kappa_acosf": ("kappa_asinf",)}
LIBM_CALLS = {"kappa_asinf": ("sqrtf",), "kappa_acosf": ("sqrtf",)}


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


def logf_model(x: np.ndarray) -> np.ndarray:
    """kappa_logf, bit for bit: x = m 2^e with m in [SQRTHF, 2 SQRTHF), t = m - 1 exactly (Sterbenz),
    log(x) = t - t^2/2 + t^3 L(t) + e ln 2 with ln 2 in two parts (exp's)."""
    x = np.asarray(x, dtype=F32)
    u = x.view(np.uint32)
    e = ((u >> 23) & 0xFF).astype(np.int32) - 126
    m = ((u & 0x007FFFFF) | np.uint32(0x3F000000)).view(F32)   # in [0.5, 1)
    low = m < F32(SQRTHF)
    e = np.where(low, e - 1, e)
    with np.errstate(all="ignore"):
        t = np.where(low, (m + m) - F32(1.0), m - F32(1.0))
        z = t * t
        y = (_horner(LOG_POLYNOMIAL, t) * t) * z
        fe = e.astype(F32)
        y = np.where(e != 0, y + F32(LN2_LO) * fe, y)
        y = y - F32(0.5) * z
        f = t + y
        f = np.where(e != 0, f + F32(LN2_HI) * fe, f)
    f = np.where(u == 0x7F800000, F32(np.inf), f)
    f = np.where(u >= 0x80000000, F32(np.nan), f)                       # x < 0
    f = np.where((u & 0x7F800000) == 0, F32(-np.inf), f)                # +-0 and subnormals (0 on the AVR)
    return np.where(np.isnan(x), x, f).astype(F32)


def atanf_model(x: np.ndarray) -> np.ndarray:
    """kappa_atanf, bit for bit."""
    x = np.asarray(x, dtype=F32)
    a = np.abs(x)
    with np.errstate(all="ignore"):
        big = a > F32(ATAN_T3P8)
        mid = ~big & (a > F32(ATAN_TP8))
        t = np.where(big, F32(-1.0) / a, np.where(mid, (a - F32(1.0)) / (a + F32(1.0)), a))
        y0 = np.where(big, F32(PIO2), np.where(mid, F32(PIO4), F32(0.0)))
        z = t * t
        f = y0 + (((_horner(ATAN_POLYNOMIAL, z) * z) * t) + t)
        f = np.where(np.signbit(x), -f, f)
    f = np.where(a < F32(TINY), x, f)
    return np.where(np.isnan(x), x, f).astype(F32)


def _half_exp_beyond(a: np.ndarray) -> np.ndarray:
    """e^a / 2 where e^a overflows (a > EXP_X_MAX): (e^(a/2) / 2) e^(a/2); +inf beyond 89.4."""
    h = expf_model(a * F32(0.5))
    return (h * F32(0.5)) * h


def sinhf_model(x: np.ndarray) -> np.ndarray:
    """kappa_sinhf, bit for bit: the polynomial for |x| <= 1, else (e - 1/e) / 2 with e = kappa_expf(|x|)."""
    x = np.asarray(x, dtype=F32)
    a = np.abs(x)
    with np.errstate(all="ignore"):
        s = x * x
        small = ((_horner(SINH_POLYNOMIAL, s) * s) * x) + x
        e = expf_model(a)
        large = np.where(a > F32(EXP_X_MAX), _half_exp_beyond(a), F32(0.5) * e - F32(0.5) / e)
        large = np.where(np.signbit(x), -large, large)
        f = np.where(a <= F32(1.0), small, large)
    f = np.where(a < F32(TINY), x, f)
    return np.where(np.isnan(x), x, f).astype(F32)


def coshf_model(x: np.ndarray) -> np.ndarray:
    """kappa_coshf, bit for bit: (e + 1/e) / 2 with e = kappa_expf(|x|)."""
    x = np.asarray(x, dtype=F32)
    a = np.abs(x)
    with np.errstate(all="ignore"):
        e = expf_model(a)
        f = np.where(a > F32(EXP_X_MAX), _half_exp_beyond(a), F32(0.5) * e + F32(0.5) / e)
    return np.where(np.isnan(x), x, f).astype(F32)


def asinf_model(x: np.ndarray) -> np.ndarray:
    """kappa_asinf, bit for bit: beyond |x| = 1/2, asin(x) = pi/2 - 2 asin(sqrt((1 - |x|)/2))."""
    x = np.asarray(x, dtype=F32)
    a = np.abs(x)
    with np.errstate(all="ignore"):
        far = a > F32(0.5)
        half = F32(0.5) * (F32(1.0) - a)
        s = np.where(far, np.sqrt(half), a)
        z = np.where(far, half, a * a)
        f = ((_horner(ASIN_POLYNOMIAL, z) * z) * s) + s
        f = np.where(far, F32(PIO2) - (f + f), f)
        f = np.where(np.signbit(x), -f, f)
    f = np.where(a < F32(TINY), x, f)
    f = np.where(a > F32(1.0), F32(np.nan), f)
    return np.where(np.isnan(x), x, f).astype(F32)


def acosf_model(x: np.ndarray) -> np.ndarray:
    """kappa_acosf, bit for bit: 2 asin(sqrt((1 - x)/2)) above 1/2, pi - 2 asin(sqrt((1 + x)/2))
    below -1/2, pi/2 - asin(x) between."""
    x = np.asarray(x, dtype=F32)
    with np.errstate(all="ignore"):
        above = F32(2.0) * asinf_model(np.sqrt(F32(0.5) - F32(0.5) * x))
        below = F32(PI) - F32(2.0) * asinf_model(np.sqrt(F32(0.5) + F32(0.5) * x))
        f = np.where(x > F32(0.5), above, np.where(x < F32(-0.5), below, F32(PIO2) - asinf_model(x)))
    f = np.where(np.abs(x) > F32(1.0), F32(np.nan), f)
    return np.where(np.isnan(x), x, f).astype(F32)


MODELS = {"exp": expf_model, "sin": sinf_model, "cos": cosf_model, "tanh": tanhf_model, "log": logf_model,
          "atan": atanf_model, "sinh": sinhf_model, "cosh": coshf_model, "asin": asinf_model, "acos": acosf_model}
EXACT = {"exp": np.exp, "sin": np.sin, "cos": np.cos, "tanh": np.tanh, "log": np.log, "atan": np.arctan,
         "sinh": np.sinh, "cosh": np.cosh, "asin": np.arcsin, "acos": np.arccos}


def error_scale(kind: str, exact: np.ndarray) -> np.ndarray:
    """What an error is measured against, as the error models count it: |f| for exp, log, sinh
    and cosh (relative), max(|f|, 1) for the others."""
    return np.abs(exact) if kind in RELATIVE else np.maximum(np.abs(exact), 1.0)


def error_units(kind: str, x: np.ndarray) -> np.ndarray:
    """|model(x) - f(x)| in UNIT of error_scale, f in float64 (1e-16 relative); 0 where they are
    equal (an exact zero or infinity included)."""
    x = np.asarray(x, dtype=F32)
    with np.errstate(all="ignore"):
        exact = EXACT[kind](x.astype(np.float64))
        got = MODELS[kind](x).astype(np.float64)
        same = (got == exact) | (np.isnan(got) & np.isnan(exact))
        return np.where(same, 0.0, np.abs(got - exact) / (error_scale(kind, exact) * UNIT))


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
    order = ("kappa_expf", "kappa_sincosf", "kappa_sinf", "kappa_cosf", "kappa_tanhf", "kappa_logf",
             "kappa_atanf", "kappa_sinhf", "kappa_coshf", "kappa_asinf", "kappa_acosf")
    return [h for h in order if h in out]


def horner(result: str, coefficients, x: str) -> list[str]:
    """C lines computing `result` = the polynomial in `x` by Horner's rule, as `_horner` does."""
    from kappa.codegen.float_c import c_float

    lines = [f"float {result} = {c_float(coefficients[0])};"]
    return lines + [f"{result} = {result} * {x} + {c_float(c)};" for c in coefficients[1:]]


def template_context(helpers) -> dict:
    """What codegen/templates/kappa_functions.c.j2 renders: the functions and their constants."""
    from kappa.codegen.float_c import c_float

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
        "tiny_bits": bits(TINY), "pi": c_float(PI), "pio2": c_float(PIO2), "pio4": c_float(PIO4),
        "log_sqrthf_bits": bits(SQRTHF), "ln2_hi": c_float(LN2_HI), "ln2_lo": c_float(LN2_LO),
        "log_horner": horner("p", LOG_POLYNOMIAL, "t"), "atan_t3p8_bits": bits(ATAN_T3P8),
        "atan_tp8_bits": bits(ATAN_TP8), "atan_horner": horner("p", ATAN_POLYNOMIAL, "z"),
        "sinh_horner": horner("p", SINH_POLYNOMIAL, "s"), "asin_horner": horner("p", ASIN_POLYNOMIAL, "z"),
    }


if __name__ == "__main__":   # the exhaustive checks behind the docstring's figures
    for kind, lo, hi in (("exp", EXP_X_MIN, EXP_X_MAX), ("sin", 0.0, TRIG_X_MAX), ("cos", 0.0, TRIG_X_MAX),
                         ("tanh", 0.0, 45.0), ("log", 1e-37, 3.4e38), ("atan", 0.0, 3.4e38), ("sinh", 0.0, 89.5),
                         ("cosh", 0.0, 89.5), ("asin", 0.0, 1.0), ("acos", -1.0, 1.0)):
        worst, where, count = max_error_units(kind, lo, hi)
        print(f"kappa_{kind}f: at most {worst:.3f} UNIT over {count} float32 arguments in [{lo}, {hi}],"
              f" at x = {where!r}")
