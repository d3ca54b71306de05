"""kappa_expf: the float32 exp of the generated setters, the same bits on the host and the AVR.

Why not libm's expf: the derived constants (the ESO's pole exp(-Ts/eps) of the "current" and
"zoh" discretisations) are computed by the board after every `param set`, and by the host's SIL
library. avr-libc's expf and glibc's differ in the last bits for about half the arguments of
the lever arm's tunable box, so after tuning the board's gains are not the SIL's and PIL stops
matching SIL bit for bit (fig12 at eps = 0.03: 2480 of 2501 torques differed). avr-libc's expf
is also up to 6.4 UNIT (2^-24 |exp x|) off, beyond the 4 UNIT the error models allow a library
function (`codegen.float_c.LIBM_ULPS`, `codegen.fixed.error_bound.LIBM_ULPS`).

kappa_expf uses only float + - * (correctly rounded on both targets: the SIL/PIL tests compare
whole runs bit for bit), int <-> float conversions of small integers (exact) and the exponent
bits, so every IEEE 754 binary32 target computes the same result; `expf_model` is the same
sequence in numpy float32, and tests/test_float_exp.py checks all three against each other and
against float64 exp:

    n = nearest integer to x log2(e)
    r = (x - n C1) - n C2        Cody and Waite: C1 + C2 = ln 2, n C1 exact
    exp(r) = 1 + r + r^2 P(r)     |r| <= ln(2)/2 (a little more where n rounds off), Cephes' P
    exp(x) = exp(r) 2^n          2^n from its exponent bits (n = 128: 2 exp(r) 2^127)

Error: at most 1.37 UNIT (0.99 ulp) over every float32 in [X_MIN, X_MAX], measured
exhaustively (2.2e9 arguments, 3 minutes: `python -m codegen.float_exp`). Below X_MIN the result
would be within 1 % of FLT_MIN or subnormal; it is 0 (avr-libc has no subnormals), an absolute
error below 1.2e-38. Above X_MAX it is +inf; NaN stays NaN.
"""

from __future__ import annotations

import numpy as np

F32 = np.float32

#: arguments whose exp is a normal float32 (exp(X_MIN) = 1.18e-38 > FLT_MIN) and finite
X_MIN = -87.33
X_MAX = 88.72283172607422  # the largest float32 x with exp(x) <= FLT_MAX
LOG2E = 1.4426950408889634
#: ln 2 = LN2_HI + LN2_LO; LN2_HI = 355/512 has 9 significant bits, so n LN2_HI is exact
LN2_HI = 0.693359375
LN2_LO = -2.12194440e-4
#: Cephes' expf polynomial: exp(r) ~ 1 + r + r^2 (P[0] r^5 + ... + P[5]), highest power first
POLYNOMIAL = (1.9875691500e-4, 1.3981999507e-3, 8.3334519073e-3, 4.1665795894e-2, 1.6666665459e-1,
              5.0000001201e-1)
#: measured bound, in UNIT = 2^-24 of |exp(x)| (tests/test_float_exp.py checks it)
ERROR_UNITS = 1.5


def expf_model(x: np.ndarray) -> np.ndarray:
    """kappa_expf of float32 `x`, bit for bit (numpy float32 rounds every op as C does)."""
    x = np.asarray(x, dtype=F32)
    with np.errstate(over="ignore", invalid="ignore"):
        t = x * F32(LOG2E)
        n = np.trunc(np.where(np.signbit(x), t - F32(0.5), t + F32(0.5))).astype(np.int16)
        fn = n.astype(F32)
        r = (x - fn * F32(LN2_HI)) - fn * F32(LN2_LO)
        p = np.full_like(r, F32(POLYNOMIAL[0]))
        for c in POLYNOMIAL[1:]:
            p = p * r + F32(c)
        y = (p * (r * r) + r) + F32(1.0)
        big = n > 127
        y = np.where(big, y * F32(2.0), y)
        e = np.where(big, n - 1, n).astype(np.int32)
        scale = ((np.clip(e, -126, 127) + 127).astype(np.uint32) << 23).view(F32)
        y = y * scale
    y = np.where(x > F32(X_MAX), F32(np.inf), y)
    y = np.where(x < F32(X_MIN), F32(0.0), y)
    return np.where(np.isnan(x), x, y).astype(F32)


def error_units(x: np.ndarray) -> np.ndarray:
    """|kappa_expf(x) - exp(x)| in UNIT (2^-24 |exp(x)|), exp in float64 (1e-16 relative)."""
    exact = np.exp(np.asarray(x, dtype=F32).astype(np.float64))
    return np.abs(expf_model(x).astype(np.float64) - exact) / (exact * 2.0**-24)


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


def max_error_units(lo: float = X_MIN, hi: float = X_MAX, stride: int = 1) -> tuple[float, float, int]:
    """(largest error in UNIT, the argument where it is, how many arguments) over [lo, hi]."""
    worst, where, count = 0.0, float("nan"), 0
    for x in floats_between(lo, hi, stride):
        e = error_units(x)
        k = int(np.argmax(e))
        if e[k] > worst:
            worst, where = float(e[k]), float(x[k])
        count += len(x)
    return worst, where, count


def template_context() -> dict:
    """The constants of kappa_expf for codegen/templates/kappa_expf.c.j2, as C float literals."""
    from codegen.float_c import c_float

    def bits(v: float) -> str:
        return f"0x{int(F32(v).view(np.uint32)):08X}UL"

    return {"exp_x_min": c_float(X_MIN), "exp_x_max": c_float(X_MAX), "exp_x_min_bits": bits(X_MIN),
            "exp_x_max_bits": bits(X_MAX), "exp_log2e": c_float(LOG2E),
            "exp_ln2_hi": c_float(LN2_HI), "exp_ln2_lo": c_float(LN2_LO),
            "exp_polynomial": [c_float(c) for c in POLYNOMIAL], "exp_error_units": ERROR_UNITS}


if __name__ == "__main__":   # the exhaustive check of the docstring's figure
    worst, where, count = max_error_units()
    print(f"kappa_expf: at most {worst:.3f} UNIT (2^-24 |exp x|) over {count} float32 arguments "
          f"in [{X_MIN}, {X_MAX}], at x = {where!r}")
