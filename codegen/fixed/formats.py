"""Fixed-point formats: a word length (16 or 32 bits, signed) and a fraction length per value.

A value in format Fmt(w, f) is an integer q with |q| <= 2^(w-1) - 1 standing for q * 2^-f.
The range is kept symmetric (the most negative integer is never used) so that negation and
fabs cannot overflow. `f` may be negative (coarser than 1) or larger than `w` (a small range).

`frac_bits(magnitude, w)` is the largest f that holds |x| <= magnitude in w bits. The word
length of each value is the design choice; `codegen.fixed.design` picks them against the error
budget with the AVR cost model defined here (`CostModel`), calibrated on the emulated ATmega328P.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

WORDS = (16, 32)


@dataclass(frozen=True)
class Fmt:
    """Signed fixed-point format: w-bit integer q means q * 2^-f."""

    w: int
    f: int

    def __post_init__(self) -> None:
        if self.w not in WORDS:
            raise ValueError(f"word length {self.w}: only 16 and 32 bits")

    @property
    def qmax(self) -> int:
        return (1 << (self.w - 1)) - 1

    @property
    def lsb(self) -> float:
        return math.ldexp(1.0, -self.f)

    @property
    def ctype(self) -> str:
        return f"int{self.w}_t"

    @property
    def max_value(self) -> float:
        return self.qmax * self.lsb

    def quantise(self, x: float) -> int:
        """Nearest integer of x * 2^f (ties away from zero), saturated to the range."""
        q = math.floor(abs(x) * math.ldexp(1.0, self.f) + 0.5)
        q = min(q, self.qmax)
        return -q if x < 0 else q

    def quantise_array(self, x) -> "np.ndarray":
        """`quantise` of every element of x (int64), with the same float64 operations: |x| times
        the exact power 2^f, + 0.5, floor, saturated to qmax before the conversion to int."""
        x = np.asarray(x, dtype=float)
        q = np.minimum(np.floor(np.abs(x) * math.ldexp(1.0, self.f) + 0.5), float(self.qmax)).astype(np.int64)
        return np.where(x < 0, -q, q)

    def value(self, q: int) -> float:
        return math.ldexp(float(q), -self.f)

    def describe(self) -> str:
        """Q notation: Q<integer bits>.<fraction bits> in w bits."""
        return f"Q{self.w - 1 - self.f}.{self.f} (int{self.w})"


@lru_cache(maxsize=65536)
def frac_bits(magnitude: float, w: int) -> int:
    """Largest f with magnitude * 2^f <= 2^(w-1) - 1 (for magnitude 0: w - 1). Remembered: the
    design's lowerings ask for the same magnitudes many thousand times."""
    qmax = (1 << (w - 1)) - 1
    if magnitude <= 0.0:
        return w - 1
    f = math.floor(math.log2(qmax / magnitude))
    while math.ldexp(magnitude, f + 1) <= qmax:
        f += 1
    while math.ldexp(magnitude, f) > qmax:
        f -= 1
    return f


def fmt_for(magnitude: float, w: int, margin: float = 2.0**-12) -> Fmt:
    """The finest w-bit format that holds |x| <= magnitude * (1 + margin) (margin for errors)."""
    return Fmt(w, frac_bits(magnitude * (1.0 + margin) + 1e-300, w))


# --------------------------------------------------------------------------- AVR cost model
@dataclass(frozen=True)
class CostModel:
    """ATmega328P cycles per operation of the generated C (avr-gcc 5.4 -Os), measured in simavr.

    Used to rank word-length choices; the real count comes from firmware/bench_fixed. Products
    with the inline MULS/MULSU primitives (codegen.fixed.primitives); shifts with the byte-move +
    unrolled-bit helpers; loads and stores of struct fields; some allowance for register moves.
    """

    m16: float = 22.0
    m32x16: float = 56.0
    m24x16: float = 49.0  # m32x16 whose 32-bit factor fits 24 bits (the AVR assembly's count)
    m32x32: float = 130.0
    add16: float = 3.0
    add32: float = 6.0
    load16: float = 4.0
    load32: float = 8.0
    shift_bit16: float = 2.0
    shift_bit32: float = 4.0
    shift_byte32: float = 4.0
    widen: float = 3.0
    compare16: float = 6.0
    compare32: float = 10.0
    table: float = 30.0

    def mul(self, wa: int, wb: int) -> float:
        return {(16, 16): self.m16, (32, 16): self.m32x16, (16, 32): self.m32x16, (24, 16): self.m24x16,
                (32, 32): self.m32x32}[(wa, wb)]

    def shift(self, s: int, w: int, headroom: int = 0) -> float:
        """Cost of a shift by s bits (s < 0: right) on a w-bit value (whole bytes are moves).

        A right shift by 8 k + b, b >= 5, costs 8 - b bit steps when the value has that much
        headroom and 8 (k + 1) bytes are inside the word (see codegen.fixed.primitives.shift_source).
        """
        if s == 0:
            return 0.0
        bits = abs(s) % 8
        if s < 0 and bits >= 5 and headroom >= 8 - bits and 8 * (abs(s) // 8) + 8 < w:
            bits = 8 - bits
            whole = True
        else:
            whole = abs(s) >= 8
        per_bit = self.shift_bit16 if w == 16 else self.shift_bit32
        return (2.0 if whole else 0.0) + bits * per_bit

    def add(self, w: int) -> float:
        return self.add16 if w == 16 else self.add32

    def load(self, w: int) -> float:
        return self.load16 if w == 16 else self.load32

    def compare(self, w: int) -> float:
        return self.compare16 if w == 16 else self.compare32
