"""C99 statements of a `FixedProgram`: the integer arithmetic of codegen.fixed.program, printed.

`emit(program, inputs, outputs)` returns one declaration per node that computes something,

    const int32_t x2_correction = kappa_m16(d->obs_lc2, innovation_limited);

in evaluation order, then the output assignments. Each node is declared under its name
(`FNode.name`: the controller's name for the value, else t<index>); a node's helper locals are
its name with a suffix: _w its working value before the final shift, _x and _y a min/max's
operands, _s and _a a saturation's value, _p a table's phase. Inputs (state, measurements, derived
constants) are read where used through the C expression the caller maps them to; nodes that
only re-interpret a value (a product with 2^k) get no local. Every C fragment is computed here;
the templates only place the lines.

C semantics relied on (gcc, clang and avr-gcc all give them; the generated file checks the
first at compile time): `>>` of a negative value is an arithmetic shift (floor), and conversion
of an out-of-range unsigned value to a signed type wraps modulo 2^w. Left shifts are done on
unsigned values, so no shift of a negative value is undefined. Every constant shift goes
through a helper (`kappa_asr32_9`, ...; codegen.fixed.primitives.shift_source) that on the AVR
moves whole bytes and shifts the remaining bits unrolled, instead of avr-gcc's 7-cycle-per-bit
loop. Sums are
computed in the node's working width: int16 sums only where the range proof shows the sum fits
16 bits (on the AVR `int` is 16 bits), int32 otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from kappa.codegen.c_format import c_int  # noqa: F401 (fixed_c.c_int)
from kappa.codegen.fixed.primitives import shift_source
from kappa.codegen.fixed.program import FixedProgram, FNode, operand_bits

PRIMITIVES = ("m16", "m32x16", "m32x32")




@dataclass(frozen=True)
class Emitted:
    """C lines of a step body, the primitives and tables they use."""

    lines: tuple[str, ...]
    primitives: frozenset[str]
    tables: tuple[tuple[str, tuple[int, ...]], ...]  # (C name, values)
    shifts: tuple[str, ...] = ()  # C definitions of the constant-shift helpers used


class _Emitter:
    def __init__(self, program: FixedProgram, inputs: Mapping[tuple[int, int], str], avr_asm: bool = True) -> None:
        self.avr_asm = avr_asm
        self.shift_helpers: dict[str, str] = {}
        self.p = program
        self.inputs = inputs
        self.expr: dict[int, str] = {}
        self.lines: list[str] = []
        self.prims: set[str] = set()
        self.tables: dict[tuple[int, ...], str] = {}

    def name(self, i: int, helper: str = "") -> str:
        """Node i's C name, or with helper (e.g. "w") that of one of its helper locals."""
        return f"{self.p.nodes[i].name}_{helper}" if helper else self.p.nodes[i].name

    def width(self, i: int) -> int:
        return self.p.nodes[i].fmt.w

    def shift(self, x: str, s: int, w: int, headroom: int = 0) -> str:
        """x (a w-bit expression) shifted left by s bits (s < 0: arithmetic right, floor).

        headroom : proven spare high bits of x (lets a right shift use fewer bit steps).
        """
        if s == 0:
            return x
        name, src = shift_source("shl" if s > 0 else "asr", w, abs(s), self.avr_asm, headroom)
        self.shift_helpers[name] = src
        return f"{name}({x})"

    def shifted(self, i: int, s: int, w: int) -> str:
        """Node i's value in a w-bit expression, shifted left by s (s < 0: floor shift right)."""
        x = self.expr[i]
        node = self.p.nodes[i]
        spare = self.headroom(node, node.fmt.f, w)
        if w == 32 and self.width(i) == 16:
            x = f"(int32_t){x}"
            spare = max(spare, 16)  # any int16 times 2^16 is an int32
        return self.shift(x, s, w, max(spare - s, 0) if s > 0 else 0)  # spare bits of the result

    def round_shift(self, x: str, s: int, rounding: str, w: int, headroom: int = 0) -> str:
        """x (w-bit working value) shifted by s (left > 0, right < 0), rounded as asked."""
        if s < 0 and rounding == "nearest":
            half = c_int(1 << (-s - 1), w)
            return self.shift(f"({x} + {half})", s, w, max(headroom - 1, 0))
        return self.shift(x, s, w, headroom)

    def headroom(self, n: FNode, f: int, w: int) -> int:
        return headroom(n, f, w)

    def declare(self, i: int, ctype: str, value: str) -> None:
        self.lines.append(f"const {ctype} {self.name(i)} = {value};")
        self.expr[i] = self.name(i)

    def result(self, i: int, n: FNode, work_expr: str) -> None:
        """Declare node i from its working-value expression (post shift and narrowing)."""
        if n.post != 0:
            wname = self.name(i, "w")
            self.lines.append(f"const int{n.work}_t {wname} = {work_expr};")
            spare = self.headroom(n, n.work_f, n.work)
            if n.post > 0:   # a left shift's helper needs the spare bits of its result
                spare = max(spare - n.post, 0)
            work_expr = self.round_shift(wname, n.post, n.rounding, n.work, spare)
        ctype = n.fmt.ctype
        if n.fmt.w != n.work:
            work_expr = f"({ctype})({work_expr})"
        self.declare(i, ctype, work_expr)

    # ----------------------------------------------------------------- nodes
    def _state(self, i, n):
        self.expr[i] = self.inputs[n.port]

    _in = _state

    def _const(self, i, n):
        self.expr[i] = c_int(n.q, n.fmt.w)

    def _additive(self, i, n, op):
        a, b = n.args
        x, y = self.shifted(a, n.align[0], n.work), self.shifted(b, n.align[1], n.work)
        if n.work == 16:
            work = f"(int16_t)({x} {op} {y})"
        else:
            work = f"{x} {op} {y}"
        self.result(i, n, work)

    def _add(self, i, n):
        self._additive(i, n, "+")

    def _sub(self, i, n):
        self._additive(i, n, "-")

    def _extremum(self, i, n):
        a, b = n.args
        x, y = self.shifted(a, n.align[0], n.work), self.shifted(b, n.align[1], n.work)
        xa, yb = self.name(i, "x"), self.name(i, "y")
        self.lines.append(f"const int{n.work}_t {xa} = {x};")
        self.lines.append(f"const int{n.work}_t {yb} = {y};")
        cmp = "<" if n.kind == "fmin" else ">"
        self.result(i, n, f"(({xa} {cmp} {yb}) ? {xa} : {yb})")

    _fmin = _extremum
    _fmax = _extremum

    def _mul(self, i, n):
        a, b = n.args
        ops = []
        for j, arg in enumerate((a, b)):
            w = 16 if operand_bits(self.p, n, j) == 16 else 32   # a 24-bit factor is an int32 in C
            x = self.expr[arg]
            if n.narrow[j]:
                x = f"(int16_t){x}"
            if n.align[j] > 0:
                x = self.shift(x, n.align[j], w)
            ops.append(x)
        self.prims.add(n.prim)
        if n.unit is None:
            self.result(i, n, f"kappa_{n.prim}({ops[0]}, {ops[1]})")
            return
        j, one = n.unit
        other = n.args[1 - j]
        w_other = self.width(other)
        x = self.expr[other]
        if n.fmt.w == 32 and w_other == 16:
            x = f"(int32_t){x}"
        bypass = self.round_shift(x, n.fmt.f - self.p.nodes[other].fmt.f, n.rounding, max(n.fmt.w, w_other))
        wname = self.name(i, "w")
        product = self.round_shift(wname, n.post, n.rounding, 32)
        ctype = n.fmt.ctype
        test = self.expr[n.args[j]]
        self.lines.append(f"{ctype} {self.name(i)};")
        self.lines.append(f"if ({test} == {c_int(one, self.width(n.args[j]))}) {{   /* exactly 1: x * 1 = x */")
        self.lines.append(f"    {self.name(i)} = ({ctype})({bypass});")
        self.lines.append("} else {")
        self.lines.append(f"    const int32_t {wname} = kappa_{n.prim}({ops[0]}, {ops[1]});")
        self.lines.append(f"    {self.name(i)} = ({ctype})({product});")
        self.lines.append("}")
        self.expr[i] = self.name(i)

    def _scale(self, i, n):
        a = n.args[0]
        if n.sign > 0:
            self.expr[i] = self.expr[a]
        else:
            self.declare(i, n.fmt.ctype, f"({n.fmt.ctype})-{self.expr[a]}")

    def _neg(self, i, n):
        self.declare(i, n.fmt.ctype, f"({n.fmt.ctype})-{self.expr[n.args[0]]}")

    def _fabs(self, i, n):
        x = self.expr[n.args[0]]
        self.declare(i, n.fmt.ctype, f"({n.fmt.ctype})(({x} < 0) ? -{x} : {x})")

    def _div(self, i, n):
        a, b = n.args
        num = self.shifted(a, n.align[0], 32)
        den = self.expr[b] if self.width(b) == 32 else f"(int32_t){self.expr[b]}"
        self.result(i, n, f"({num} / {den})")

    def _table_name(self, values: tuple[int, ...], function: str) -> str:
        if values not in self.tables:
            self.tables[values] = f"kappa_table_{function}"
        return self.tables[values]

    def _periodic(self, i, n):
        t = n.table
        a = n.args[0]
        self.prims.add(t.prim)
        x = self.expr[a] if self.width(a) == (16 if t.prim == "m16" else 32) else f"(int16_t){self.expr[a]}"
        product = f"kappa_{t.prim}({x}, {c_int(t.mult, 16)})"
        phase = self.round_shift(product, t.shift, "floor", 32)
        table = self._table_name(t.values, "sin")
        offset = f" + {t.offset}u" if t.offset else ""
        p = self.name(i, "p")
        self.lines.append(f"const uint16_t {p} = (uint16_t)((uint16_t)({phase}){offset});")
        self.declare(i, "int16_t", f"kappa_interpolate({table}, {p})")

    _sin = _periodic
    _cos = _periodic

    def _tanh(self, i, n):
        t = n.table
        a = n.args[0]
        x = self.expr[a] if self.width(a) == 32 else f"(int32_t){self.expr[a]}"
        a, p = self.name(i, "a"), self.name(i, "p")
        if t.shift >= 0:
            limit = 1 << max(15 - t.shift, 0)
            self.lines.append(f"int32_t {a} = {x};")
            self.lines.append(f"if ({a} > {c_int(limit, 32)}) {a} = {c_int(limit, 32)};")
            self.lines.append(f"if ({a} < {c_int(-limit, 32)}) {a} = {c_int(-limit, 32)};")
            shifted = self.shift(a, t.shift, 32)
        else:
            shifted = self.shift(x, t.shift, 32)
        self.lines.append(f"int32_t {p} = {shifted};")
        self.lines.append(f"if ({p} > 32767L) {p} = 32767L;")
        self.lines.append(f"if ({p} < -32768L) {p} = -32768L;")
        table = self._table_name(t.values, "tanh")
        self.declare(i, "int16_t", f"kappa_interpolate({table}, (uint16_t)({p} + {t.offset}L))")

    def _sat(self, i, n):
        a = n.args[0]
        x = self.expr[a] if self.width(a) == 32 else f"(int32_t){self.expr[a]}"
        lo, hi = c_int(n.lo_q, 32), c_int(n.hi_q, 32)
        a, sat = self.name(i, "a"), self.name(i, "s")
        if n.post > 0:
            pre_lo, pre_hi = c_int(n.lo_q >> n.post, 32), c_int(-((-n.hi_q) >> n.post), 32)
            self.lines.append(f"int32_t {a} = {x};")
            self.lines.append(f"if ({a} < {pre_lo}) {a} = {pre_lo};")
            self.lines.append(f"if ({a} > {pre_hi}) {a} = {pre_hi};")
            x = a
        shifted = self.round_shift(x, n.post, n.rounding, 32)
        self.lines.append(f"int32_t {sat} = {shifted};")
        self.lines.append(f"if ({sat} < {lo}) {sat} = {lo};")
        self.lines.append(f"if ({sat} > {hi}) {sat} = {hi};")
        self.declare(i, n.fmt.ctype, f"({n.fmt.ctype}){sat}")


def headroom(n: FNode, f: int, w: int) -> int:
    """Spare high bits of node n's working value (w bits, f fraction bits), proven.

    From the node's magnitude with one bit of margin, or structurally for a product of two
    16-bit values (|a b| <= (2^15 - 1)^2 < 2^30: one bit).
    """
    import math

    structural = 1 if (n.kind == "mul" and n.prim == "m16" and n.unit is None) else 0
    peak = n.mag * 2.0 ** f * (1 + 2.0**-20) + 4
    ranged = max(int(math.floor(w - 1 - math.log2(peak))) - 1, 0) if peak > 0 else w - 1
    return max(structural, ranged)


def emit(program: FixedProgram, inputs: Mapping[tuple[int, int], str],
         outputs: Mapping[tuple[int, int], str], comments: Mapping[int, str] | None = None,
         avr_asm: bool = True,
         aliases: Mapping[tuple[int, int], tuple[int, int]] | None = None) -> Emitted:
    """C statements computing `program`.

    inputs : (input index, element) -> C expression of that integer input (e.g. "s->x1").
    outputs : (output index, element) -> C lvalue. Each is assigned as soon as its value exists
        (fewer live values, fewer register spills on the AVR), but not before the last read of
        the input it overwrites: aliases maps such an output to that input (the ESO state).
    comments : output index -> comment placed before that output's first assignment.
    """
    e = _Emitter(program, inputs, avr_asm)
    ready = store_ready(program, aliases)
    comments = dict(comments or {})
    done: set[int] = set()
    pending = sorted(outputs, key=lambda p: (ready[p], p))

    def store(port) -> None:
        o = port[0]
        if o not in done and o in comments:
            e.lines.append(f"/* {comments[o]} */")
        done.add(o)
        e.lines.append(f"{outputs[port]} = {e.expr[program.outputs[port]]};")

    for i, n in enumerate(program.nodes):
        getattr(e, f"_{n.kind}")(i, n)
        while pending and ready[pending[0]] <= i:
            store(pending.pop(0))
    for port in pending:
        store(port)
    tables = tuple((name, values) for values, name in e.tables.items())
    shifts = tuple(e.shift_helpers[k] for k in sorted(e.shift_helpers))
    return Emitted(tuple(e.lines), frozenset(e.prims), tables, shifts)


def last_reads(program: FixedProgram) -> dict[tuple[int, int], int]:
    """Input port -> the last node that reads it. Inputs, constants and products with +1 are
    read where used, so a read through them counts at the node that uses them."""
    nodes = program.nodes
    inline = {i for i, n in enumerate(nodes) if n.kind in ("state", "in", "const")
              or (n.kind == "scale" and n.sign > 0)}
    reads: list[set] = []
    for i, n in enumerate(nodes):
        r = {n.port} if n.kind in ("state", "in") else set()
        if i in inline:
            for a in n.args:
                r |= reads[a]
        reads.append(r)
    last_read: dict[tuple[int, int], int] = {}
    for i, n in enumerate(nodes):
        if i in inline:
            continue
        for a in n.args:
            for port in reads[a]:
                last_read[port] = max(last_read.get(port, -1), i)
    return last_read


def store_ready(program: FixedProgram,
                aliases: Mapping[tuple[int, int], tuple[int, int]] | None = None) -> dict[tuple[int, int], int]:
    """Output port -> the node after which it may be stored.

    As soon as its value exists (fewer live values), but not before the last read of the input
    it overwrites (`last_reads`): aliases maps such an output (the next ESO state) to that input
    (the state).
    """
    aliases = dict(aliases or {})
    last_read = last_reads(program)
    ready = {}
    for port, node in program.outputs.items():
        after = last_read.get(aliases[port], -1) if port in aliases else -1
        ready[port] = max(node, after)
    return ready
