"""C source of the integer products the fixed-point step uses (codegen.fixed.program semantics).

Each primitive is a static inline function; `primitive_sources(used, avr_asm)` returns the ones
a program uses. With avr_asm the 16 x 16 -> 32 products are inline MULS/MULSU sequences on the
AVR (avr-gcc otherwise calls __mulhisi3 / __usmulhisi3, about twice the cycles); the C fallback
is used everywhere else. Both compute the same exact products, so the integer semantics, the
Python model and the bound do not depend on the choice (tests/test_fixed_avr.py runs the AVR
build against the model).
"""

from __future__ import annotations

_M16_C = """\
/* a b, exact (16 x 16 -> 32) */
KAPPA_INLINE int32_t kappa_m16(int16_t a, int16_t b)
{
    return (int32_t)a * b;
}"""

_MUS_C = """\
/* a b for unsigned a, exact (16 x 16 -> 32) */
KAPPA_INLINE int32_t kappa_mus(uint16_t a, int16_t b)
{
    return (int32_t)a * b;
}"""

_M16_AVR = """\
/* a b, exact (16 x 16 -> 32); on the AVR one MULS, MUL and two MULSU (about 20 cycles) */
KAPPA_INLINE int32_t kappa_m16(int16_t a, int16_t b)
{
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
    int32_t r;
    __asm__ (
        "clr  r26            \\n\\t"
        "mul  %A1, %A2       \\n\\t"
        "movw %A0, r0        \\n\\t"
        "muls %B1, %B2       \\n\\t"
        "movw %C0, r0        \\n\\t"
        "mulsu %B1, %A2      \\n\\t"
        "sbc  %D0, r26       \\n\\t"
        "add  %B0, r0        \\n\\t"
        "adc  %C0, r1        \\n\\t"
        "adc  %D0, r26       \\n\\t"
        "mulsu %B2, %A1      \\n\\t"
        "sbc  %D0, r26       \\n\\t"
        "add  %B0, r0        \\n\\t"
        "adc  %C0, r1        \\n\\t"
        "adc  %D0, r26       \\n\\t"
        "clr  r1             \\n\\t"
        : "=&r" (r)
        : "a" (a), "a" (b)
        : "r26");
    return r;
#else
    return (int32_t)a * b;
#endif
}"""

_MUS_AVR = """\
/* a b for unsigned a, exact (16 x 16 -> 32); on the AVR two MUL and two MULSU (about 20 cycles) */
KAPPA_INLINE int32_t kappa_mus(uint16_t a, int16_t b)
{
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
    int32_t r;
    __asm__ (
        "clr  r26            \\n\\t"
        "mul  %A1, %A2       \\n\\t"
        "movw %A0, r0        \\n\\t"
        "mulsu %B2, %B1      \\n\\t"
        "movw %C0, r0        \\n\\t"
        "mul  %B1, %A2       \\n\\t"
        "add  %B0, r0        \\n\\t"
        "adc  %C0, r1        \\n\\t"
        "adc  %D0, r26       \\n\\t"
        "mulsu %B2, %A1      \\n\\t"
        "sbc  %D0, r26       \\n\\t"
        "add  %B0, r0        \\n\\t"
        "adc  %C0, r1        \\n\\t"
        "adc  %D0, r26       \\n\\t"
        "clr  r1             \\n\\t"
        : "=&r" (r)
        : "a" (a), "a" (b)
        : "r26");
    return r;
#else
    return (int32_t)a * b;
#endif
}"""

_M32X16 = """\
/* floor(a b / 2^16), exact: hi(a) b + floor(lo(a) b / 2^16) */
KAPPA_INLINE int32_t kappa_m32x16(int32_t a, int16_t b)
{
    return kappa_m16((int16_t)(a >> 16), b) + (kappa_mus((uint16_t)a, b) >> 16);
}"""

_M32X32 = """\
/* floor(a b / 2^32) - d, d in [0, 3): hi hi + floor(hi lo / 2^16) + floor(lo hi / 2^16) */
KAPPA_INLINE int32_t kappa_m32x32(int32_t a, int32_t b)
{
    const int16_t ah = (int16_t)(a >> 16);
    const int16_t bh = (int16_t)(b >> 16);
    return kappa_m16(ah, bh) + (kappa_mus((uint16_t)b, ah) >> 16) + (kappa_mus((uint16_t)a, bh) >> 16);
}"""


def primitive_sources(used, avr_asm: bool = True) -> list[str]:
    """C definitions of the products in `used` ("m16", "m32x16", "m32x32") and what they need."""
    used = set(used)
    need_mus = bool(used & {"m32x16", "m32x32"})
    out = []
    if used:
        out.append(_M16_AVR if avr_asm else _M16_C)
    if need_mus:
        out.append(_MUS_AVR if avr_asm else _MUS_C)
    if "m32x16" in used:
        out.append(_M32X16)
    if "m32x32" in used:
        out.append(_M32X32)
    return out


def shift_source(kind: str, w: int, s: int, avr_asm: bool = True, headroom: int = 0) -> tuple[str, str]:
    """(name, C definition) of a constant shift helper: kind "asr" (floor) or "shl", w bits.

    avr-gcc 5.4 shifts a 32-bit value by a constant that is not a multiple of 8 in a loop of 7
    cycles per bit (x >> 9: 63 cycles); these helpers move whole bytes in C and shift the rest
    of the bits unrolled in inline assembly (4 cycles per bit, 2 for 16-bit values). A right
    shift by 8 k + b with b >= 5 is done as a left shift by 8 - b and a right shift by 8 (k + 1)
    when the value has that many bits of headroom (proven by the range analysis): the same
    floor, fewer bit steps. A left shift by 8 k + b, b >= 5, is likewise a left shift by
    8 (k + 1) and a right shift by 8 - b when the result has 8 - b bits of headroom (the low bits
    the right shift drops are zeros: exact).
    """
    whole, bits = 8 * (s // 8), s % 8
    trick = avr_asm and bits >= 5 and headroom >= 8 - bits
    name = f"kappa_{kind}{w}_{s}" + ("h" if trick else "")
    ctype = f"int{w}_t"
    utype = f"uint{w}_t"
    asr = "asr %B0\\n\\tror %A0" if w == 16 else "asr %D0\\n\\tror %C0\\n\\tror %B0\\n\\tror %A0"
    lsl = "lsl %A0\\n\\trol %B0" if w == 16 else "lsl %A0\\n\\trol %B0\\n\\trol %C0\\n\\trol %D0"

    def unrolled(n: int, step: str) -> str:
        return f"__asm__ (\".rept {n}\\n\\t{step}\\n\\t.endr\" : \"+r\" (x));"

    def bytes_moved(k: int) -> str:
        return f"x = x >> {k};" if kind == "asr" else f"x = ({ctype})(({utype})x << {k});"

    c_expr = f"x >> {s}" if kind == "asr" else f"({ctype})(({utype})x << {s})"
    forward, back = (asr, lsl) if kind == "asr" else (lsl, asr)
    if trick:   # one byte too far, then 8 - bits steps back (done first for asr: no low bit lost)
        steps = [bytes_moved(whole + 8), unrolled(8 - bits, back)]
        if kind == "asr":
            steps.reverse()
    else:
        steps = ([bytes_moved(whole)] if whole else []) + [unrolled(bits, forward)]
    if not avr_asm or bits == 0:
        body = f"    return {c_expr};"
    else:
        body = "#if defined(__AVR__)\n" + "".join(f"    {x}\n" for x in steps) + \
            f"    return x;\n#else\n    return {c_expr};\n#endif"
    src = f"KAPPA_INLINE {ctype} {name}({ctype} x)\n{{\n{body}\n}}"
    return name, src
