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

#: The 16 x 16 -> 32 products as AVR instructions on named operands: a0 a1 and b0 b1 the operand
#: bytes (in r16-r23, which MULS and MULSU read), o0-o3 the result (two register pairs, apart
#: from the operands), z a register holding zero while r1 holds a product's high byte. The
#: inline assembly below and codegen.fixed.avr_asm print the same sequences.
M16_SEQUENCE = (
    "clr z", "mul a0, b0", "movw o0, r0", "muls a1, b1", "movw o2, r0",
    "mulsu a1, b0", "sbc o3, z", "add o1, r0", "adc o2, r1", "adc o3, z",
    "mulsu b1, a0", "sbc o3, z", "add o1, r0", "adc o2, r1", "adc o3, z", "clr r1",
)
#: a unsigned, b signed
MUS_SEQUENCE = (
    "clr z", "mul a0, b0", "movw o0, r0", "mulsu b1, a1", "movw o2, r0",
    "mul a1, b0", "add o1, r0", "adc o2, r1", "adc o3, z",
    "mulsu b1, a0", "sbc o3, z", "add o1, r0", "adc o2, r1", "adc o3, z", "clr r1",
)

#: a one signed byte (a0), b signed, o0-o3 = a b sign-extended (the top of a 24 x 16 product;
#: only codegen.fixed.avr_asm prints it)
M8X16_SEQUENCE = (
    "clr z", "mulsu a0, b0", "movw o0, r0", "sbc o2, o2", "mov o3, o2",
    "muls a0, b1", "sbc o3, z", "add o1, r0", "adc o2, r1", "adc o3, z", "clr r1",
)


def render_sequence(sequence, names) -> list[str]:
    """The instructions of a sequence with each named operand replaced by names[operand]."""
    out = []
    for line in sequence:
        op, _, rest = line.partition(" ")
        args = [names.get(a.strip(), a.strip()) for a in rest.split(",")] if rest else []
        out.append(f"{op} {', '.join(args)}".rstrip())
    return out


_INLINE_NAMES = {"a0": "%A1", "a1": "%B1", "b0": "%A2", "b1": "%B2",
                 "o0": "%A0", "o1": "%B0", "o2": "%C0", "o3": "%D0", "z": "r26"}


def _inline_avr(signature: str, doc: str, sequence) -> str:
    body = "".join(f'        "{line:<20} \\n\\t"\n' for line in render_sequence(sequence, _INLINE_NAMES))
    return f"""\
/* {doc} */
KAPPA_INLINE {signature}
{{
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
    int32_t r;
    __asm__ (
{body}        : "=&r" (r)
        : "a" (a), "a" (b)
        : "r26");
    return r;
#else
    return (int32_t)a * b;
#endif
}}"""


_M16_AVR = _inline_avr("int32_t kappa_m16(int16_t a, int16_t b)",
                       "a b, exact (16 x 16 -> 32); on the AVR one MULS, MUL and two MULSU (about 20 cycles)",
                       M16_SEQUENCE)
_MUS_AVR = _inline_avr("int32_t kappa_mus(uint16_t a, int16_t b)",
                       "a b for unsigned a, exact (16 x 16 -> 32); on the AVR two MUL and two MULSU (about 20 cycles)",
                       MUS_SEQUENCE)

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
    trick = avr_asm and bits >= 5 and headroom >= 8 - bits and whole + 8 < w   # (a move by w bits is undefined)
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
