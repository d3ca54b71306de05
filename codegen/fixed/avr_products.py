"""Lowering of the products and the tables of the AVR step (codegen.fixed.avr_lower).

The products are the MUL/MULS/MULSU sequences of codegen.fixed.primitives, their operands
copied into r16-r23 only when they are not there (`codegen.fixed.avr_regs.Allocator.staged`);
a 32 x 16 product whose wide factor is proven to fit 24 bits (`FNode.fits24`) multiplies that
factor's third byte alone (M8X16_SEQUENCE: 6 MUL instructions instead of 8).

The exactly-1 test of a product's factor (kappa_w, which the setter caps at 1) reads its top
byte from d through the scratch register, holding no pair across the two paths; the bypass
shifts the other factor in its own registers when nothing reads it after; the product path
(not the defaults') may take the registers of values already stored and reads them back
before the paths join (`restore`), so the registers the bypass needs decide how many are saved.

sin, cos and tanh read their tables in flash (codegen.fixed.program.TableSpec) and interpolate
between two entries with one MULSU and one MUL.
"""

from __future__ import annotations

from kappa.codegen.fixed.avr_code import SCRATCH, ZERO, ZERO_OF_PRODUCT, AsmUnsupported, byte_values
from kappa.codegen.fixed.avr_ir import NOT_ONE, Ptr
from kappa.codegen.fixed.avr_regs import Memory, Value
from kappa.codegen.fixed.primitives import M8X16_SEQUENCE, M16_SEQUENCE, MUS_SEQUENCE
from kappa.codegen.fixed.program import FNode, operand_bits

#: free pairs made before the two paths of a unit factor (nothing moves on the bypass): the
#: 32-bit result's two and one for the bypass's shift; the product path makes its own room
#: (`restore`). Four, with values moved out of r16-r23 beforehand (before `restore`),
#: measured 3 cycles more for the lever arm.
ROOM_BEFORE_UNIT = 3
#: the high half of MUS_SEQUENCE: its low byte only lends the carry (`add_high_half`)
_MUS_HIGH = tuple("mov o1, r1" if line == "movw o0, r0" else line for line in MUS_SEQUENCE)


def product(lw, a: list[int], b: list[int], out: list[int], unsigned_a: bool = False, sign_byte: bool = False) -> None:
    """out (4 fresh registers) = a b, 16 x 16 -> 32 exact; a unsigned if unsigned_a; with
    sign_byte, a's high byte is only the sign of its low byte, which alone is multiplied."""
    sequence = MUS_SEQUENCE if unsigned_a else M8X16_SEQUENCE if sign_byte else M16_SEQUENCE
    lw.code.sequence(sequence, {"a0": a[0], "a1": a[1], "b0": b[0], "b1": b[1], "z": ZERO_OF_PRODUCT,
                                **{f"o{k}": r for k, r in enumerate(out)}})


def add_high_half(lw, acc: list[int], a: list[int], b: list[int]) -> None:
    """acc += floor(a b / 2^16) for unsigned a, signed b (16 bits each).

    The product sequence for unsigned a without its low byte, which only the carry needs:
    byte 1 goes to r27 and bytes 2-3 to one pair; then the sign of byte 3 in r27."""
    code = lw.code
    h = lw.alloc.temp(2)
    code.sequence(_MUS_HIGH, {"a0": a[0], "a1": a[1], "b0": b[0], "b1": b[1], "z": ZERO_OF_PRODUCT,
                              "o1": SCRATCH, "o2": h[0], "o3": h[1]})
    t1 = SCRATCH
    code.op("mov", t1, h[1])
    code.op("lsl", t1)
    code.op("sbc", t1, t1, comment="0xFF if negative")
    code.op("add", acc[0], h[0])
    code.op("adc", acc[1], h[1])
    code.op("adc", acc[2], t1)
    code.op("adc", acc[3], t1)
    lw.alloc.release(h)


def multiply(lw, n: FNode, out: list[int] | None = None) -> tuple[list[int], list[int]]:
    """The working value of product node n, in out or (None) in registers taken once the
    first operands sit in r16-r23; returns (registers, pairs taken)."""
    a_ = lw.alloc
    ops = []
    for j, arg in enumerate(n.args):
        w = 2 if operand_bits(lw.p, n, j) == 16 else 4
        src = lw.p.nodes[lw.root(arg)]
        if src.kind in ("state", "in") and w == 4 and n.align[j] == 0:
            ops.append(Memory(*lw.layout.inputs[src.port][:2]))   # halves loaded when staged
            continue
        x = lw.operand(arg, n.align[j] if src.kind == "const" else 0, src.fmt.w // 8, mul=True)
        if isinstance(x, int):   # a literal: loaded when staged
            if w != 2:
                raise AsmUnsupported(f"node {a_.names[a_.now]}: a 32-bit literal factor")
            ops.append(x)
            continue
        x = x[:w] if n.narrow[j] else x
        if n.align[j] > 0:
            x = lw.shifted(x, n.align[j], w)
        ops.append(x)
    a, b = ops
    if isinstance(a, int) and n.prim == "m16":   # the product commutes: the literal second
        a, b = b, a
    if isinstance(a, int):
        raise AsmUnsupported(f"node {a_.names[a_.now]}: a literal as the 32-bit factor")
    return product_of(lw, n.prim, a, b, out, fits24=bool(n.fits24 and n.fits24[0]))


def product_of(lw, prim: str, a, b, out: list[int] | None = None,
               fits24: bool = False) -> tuple[list[int], list[int]]:
    """The working value of `prim` (codegen.fixed.program) of a and b (registers, a Memory
    or, for b, an integer), in out or in registers taken here: (registers, pairs).
    fits24: a's integer fits 24 bits (m32x16), so hi(a) b is its third byte times b."""
    al_ = lw.alloc
    pairs: list[int] = []
    if out is None:   # r16-r23 must keep two pairs for the operands (a third is spare)
        out, pairs = al_.owned(4, avoid_mul=al_.free_mul() < 4)
    if isinstance(b, int):   # a literal factor: loaded where the product reads it
        b = al_.staged(b)
    if prim == "m16":
        sa, sb = al_.staged(a), al_.staged(b)
        product(lw, sa, sb, out)
        al_.unstage(sa)
        al_.unstage(sb)
    elif prim == "m32x16":   # (the 24-bit factor's third byte alone is multiplied)
        bs = al_.staged(b)
        byte = fits24 and isinstance(a, list) and a[2] != ZERO
        ah = al_.staged_byte(a[2]) + a[3:] if byte else al_.staged(a[2:])
        product(lw, ah, bs, out, sign_byte=fits24)
        al_.unstage(ah)
        al = al_.staged(a[:2])
        add_high_half(lw, out, al, bs)
        al_.unstage(al)
        al_.unstage(bs)
    elif prim == "m32x32":   # at most two operands in r16-r23 at a time
        ah, bh = al_.staged(a[2:]), al_.staged(b[2:])
        product(lw, ah, bh, out)
        al_.unstage(bh)
        bl = al_.staged(b[:2])
        add_high_half(lw, out, bl, ah)
        al_.unstage(bl)
        al_.unstage(ah)
        al, bh = al_.staged(a[:2]), al_.staged(b[2:])
        add_high_half(lw, out, al, bh)
        al_.unstage(al)
        al_.unstage(bh)
    else:
        raise AsmUnsupported(f"product {prim}")
    return out, pairs


def lower_mul(lw, i: int, n: FNode) -> None:
    """A product node; with a unit factor (`FNode.unit`), the bypass where it is exactly 1."""
    a, code = lw.alloc, lw.code
    if n.unit is None:
        lw.result(i, n, *multiply(lw, n))
        return
    j, one = n.unit
    w = n.fmt.w // 8
    for arg in n.args:   # in registers before the branch: no value moves inside it
        if lw.p.nodes[lw.root(arg)].kind not in ("state", "in", "const"):
            a.value(arg)
    # nothing moves on the bypass, so its room is made first (ROOM_BEFORE_UNIT); the
    # product path may take the registers of stored values and reads them back at its end
    while len(a.regs.free) < ROOM_BEFORE_UNIT and a.evictable(False):
        a.evict(False)
    final, final_pairs = a.owned(w)
    a.branching = True
    path, done = code.new_label(), code.new_label()
    branch_unless_one(lw, n.args[j], one, path)
    other = lw.root(n.args[1 - j])
    o = lw.p.nodes[other]
    shift = n.fmt.f - o.fmt.f
    x = a.value(other)
    nb = max(w, o.fmt.w // 8)
    if shift < 0 and n.rounding == "nearest":
        x = a.writable(a.extended(x, nb))
        code.add_half(x, -shift)
    bypass = lw.shifted(x, shift, nb, dst=final, in_place=a.read_last_here(other))
    if bypass is not final:
        code.copy(final, bypass[:w])
    code.op("rjmp", done)
    code.place(path)
    a.end_node()   # the paths exclude each other: the product reuses the registers
    a.restoring = []
    if n.post == 0 and w == 4:
        multiply(lw, n, final)
    else:
        lw.result(-1, n, *multiply(lw, n))
        v = a.vals.pop(-1)
        code.copy(final, v.regs)
        a.regs.give(v.pairs)
    a.end_node()
    restore(lw)
    code.place(done)
    a.branching = False
    a.vals[i] = Value(final, final_pairs)


def restore(lw) -> None:
    """End of the product path of a unit factor: the stored values it took the registers of
    are read back into them, so that both paths join with the same registers."""
    a = lw.alloc
    taken, a.restoring = a.restoring, None
    for i, _, _ in taken:
        a.regs.give(a.vals[i].pairs)
    for i, regs, pairs in taken:
        v = a.vals[i]
        for p in pairs:
            a.regs.free.remove(p)
        lw.code.note(f"{a.name(i)} back in its registers", event="restore")
        a.load(v.home[0], v.home[1], len(regs), into=regs)
        v.regs, v.pairs = regs, pairs


def branch_unless_one(lw, i: int, one: int, path: int) -> None:
    """Branch to path unless node i's integer is `one`. A derived constant (in d) is tested
    byte by byte from memory through the scratch register: no pair is held across the two
    paths, and the first byte that differs decides. Only the bytes from the one holding one's
    bit up are read: the setter caps a unit port at one (program.unit_q), and an integer no
    greater than one with those bytes equal to one's is one."""
    code = lw.code
    node = lw.p.nodes[lw.root(i)]
    base, offset, nbytes = lw.layout.inputs[node.port] if node.kind == "in" else ("", 0, 0)
    if base != "d":
        code.compare(lw.alloc.value(i), one, zero_flag=True)
        code.op("brne", path, comment=NOT_ONE, not_one=True)
        return
    assert one & (one - 1) == 0, "one is a power of two (program.unit_q)"
    for k in reversed(range((one.bit_length() - 1) // 8, nbytes)):   # the top byte first
        code.op("ldd", SCRATCH, Ptr("Z", offset + k))
        code.op("cpi", SCRATCH, byte_values(one, nbytes)[k])
        code.op("brne", path, comment=NOT_ONE, not_one=True)


# ------------------------------------------------------------------ tables
def lower_periodic(lw, i: int, n: FNode) -> None:
    """sin / cos by the table in flash (codegen.fixed.program.TableSpec, kind periodic):
    phase = floor(x mult / 2^-shift) + offset (mod 2^16), then T[idx] + floor((T[idx + 1]
    - T[idx]) frac / 256) with idx, frac the phase's high and low bytes."""
    a = lw.alloc
    t = n.table
    src = lw.p.nodes[lw.root(n.args[0])]
    x = lw.operand(n.args[0], 0, src.fmt.w // 8, mul=True)
    x = x[:2] if t.prim == "m16" else a.extended(x, 4)
    prod, pairs = product_of(lw, t.prim, x, t.mult)
    a.temps += pairs
    phase = a.writable(lw.shifted(prod, t.shift, 2))
    a.release([r for r in prod if r - r % 2 != phase[0] - phase[0] % 2 and r - r % 2 != phase[1] - phase[1] % 2])
    if t.offset:
        lw.code.add_const(phase, t.offset)
    interpolate(lw, i, "kappa_table_sin", t.values, phase)   # the C's name of the sin table


def lower_tanh(lw, i: int, n: FNode) -> None:
    """tanh by the table in flash (TableSpec, kind saturating): phase = clamp(sh(x, shift),
    -2^15, 2^15 - 1) + 2^15, x first clamped so that a left shift cannot overflow."""
    a, code = lw.alloc, lw.code
    t = n.table
    src = lw.p.nodes[lw.root(n.args[0])]
    x = a.writable(a.extended(lw.operand(n.args[0], 0, src.fmt.w // 8), 4))
    if t.shift >= 0:
        limit = 1 << max(15 - t.shift, 0)
        code.clamp(x, -limit, limit)
    p = a.writable(lw.shifted(x, t.shift, 4))
    code.clamp(p, -(1 << 15), (1 << 15) - 1)
    phase = p[:2]
    code.add_const(phase, t.offset)
    interpolate(lw, i, "kappa_table_tanh", t.values, phase)   # the C's name of the tanh table


def interpolate(lw, i: int, table: str, values: tuple[int, ...], phase: list[int]) -> None:
    """Node i = T[idx] + floor((T[idx + 1] - T[idx]) frac / 256), (frac, idx) = phase."""
    a, code = lw.alloc, lw.code
    lw.tables[table] = values
    frac, idx = phase
    y0 = a.temp(2, avoid_mul=True)
    y1 = a.temp(2, mul=True)   # becomes T[idx + 1] - T[idx], whose high byte MULSU reads
    keep = a.temp(2)
    code.op("movw", keep[0], 30, comment="keep d while Z reads the table")
    code.table_address(table)
    for _ in range(2):   # + 2 idx: int16 entries
        code.op("add", 30, idx)
        code.op("adc", 31, ZERO)
    for k, r in enumerate(y0 + y1):
        code.op("lpm", r, Ptr("Z", 0, post=k < 3))
    code.op("movw", 30, keep[0])
    a.release(keep)
    code.op("sub", y1[0], y0[0])
    code.op("sbc", y1[1], y0[1], comment="T[idx + 1] - T[idx]")
    d_hi, f = y1[1], frac
    if not 16 <= frac <= 23:   # MULSU reads r16-r23
        f = a.temp(1, mul=True)[0]
        code.op("mov", f, frac)
        a.release(phase)
    out = a.temp(2)
    code.op("mulsu", d_hi, f)
    code.op("movw", out[0], 0)
    code.op("mul", y1[0], f)
    code.op("clr", ZERO_OF_PRODUCT)
    code.op("add", out[0], 1)
    code.op("adc", out[1], ZERO_OF_PRODUCT)
    code.op("clr", ZERO)
    code.op("add", out[0], y0[0])
    code.op("adc", out[1], y0[1])
    a.define(i, out, [])
