"""The fixed-point program: the step's op list lowered to integer operations with formats.

`lower(ops, plan)` turns an `OpList` (codegen.sx_ops) into a `FixedProgram`: one `FNode` per
value, in evaluation order, each with its format (`Fmt`) and the exact integer operation that
computes it. The three consumers of a program share these semantics and nothing else:

- `codegen.fixed.int_model` runs it in numpy int64 (bit-exact model and overflow check),
- `codegen.fixed.error_bound` bounds |value - real value| of every node over boxes,
- `codegen.fixed.fixed_c` prints it as C99.

Integer semantics (all shifts arithmetic; `sh(x, s)` is x * 2^s for s >= 0 and
floor(x / 2^-s) for s < 0; "nearest" adds 2^(-s-1) before a right shift):

    state/in/derived  q read from the state, the input or the derived-constant struct
    const             q (a literal)
    add, sub          work = sh(A, align[0]) +- sh(B, align[1])   (in `work` bits)
    mul  m16          work = A * B                                 (16 x 16 -> 32, exact)
         (with `unit` = (j, one): if operand j is exactly 1, q = sh(other, f - f_other), exact)
         m32x16       work = hi(A) * B + floor(lo(A) * B / 2^16)   (= floor(A B / 2^16), exact;
                      `fits24`: A is proven to fit 24 bits, which only the AVR assembly uses)
         m32x32       work = hi(A) hi(B) + floor(hi(A) lo(B) / 2^16) + floor(lo(A) hi(B) / 2^16)
                      (= floor(A B / 2^32) - d, d in [0, 3))
         (hi(A) = floor(A / 2^16) as int16, lo(A) = A mod 2^16 as uint16; the operands are
         first shifted left by align[j] >= 0, so each uses its whole container, or read as
         int16 when a 32-bit value fits 16 bits: `narrow`)
    scale             work = sign * A                              (a product with +-2^k)
    neg, fabs         work = -A, |A|
    fmin, fmax        work = min/max(sh(A, align[0]), sh(B, align[1]))
    div               work = trunc(sh(A, align[0]) / B)            (C division, 32 bits)
    sin, cos, tanh    table lookup with linear interpolation (see `TableSpec`)
    sat               work = clamp(sh(A, post), lo_q, hi_q)        (the stored ESO state)
    result            q = sh(work, post) (rounded as `rounding` says), then narrowed to fmt.w

Every format is chosen from the node's proven range (`Plan.magnitude`), so no value and no
intermediate leaves its container; `error_bound.overflow_report` re-checks each container
against the ranges with errors included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from kappa.codegen.c_format import c_identifier, unique_names
from kappa.codegen.fixed.formats import Fmt, frac_bits
from kappa.codegen.quantities import STATE
from kappa.codegen.sx_ops import OpList, UnsupportedOpError

#: table length (entries = TABLE_N + 1) and the interpolation fraction bits of every table
TABLE_N = 256
TABLE_FRAC = 14  # table values are Q1.14
PHASE_BITS = 16  # one turn (sin/cos) or the whole domain (tanh) is 2^16 phase units
TANH_LIMIT = 8.0  # tanh is tabulated on [-8, 8] and saturates outside (error < 2.3e-7)

SUPPORTED = ("add", "sub", "mul", "div", "neg", "twice", "sq", "inv", "fabs", "fmin", "fmax",
             "sin", "cos", "tanh", "constpow")


@dataclass(frozen=True)
class TableSpec:
    """A function by table + linear interpolation on a 16-bit phase.

    kind "periodic" (sin, cos): phase = floor(x * 2^16 / (2 pi)) mod 2^16 via the product of x
    with `mult` (a Q?.mult_f constant) and a shift; cos adds a quarter turn (`offset`).
    kind "saturating" (tanh): phase = clamp(sh(x, shift) + 2^15, 0, 2^16 - 1), the domain
    [-TANH_LIMIT, TANH_LIMIT] mapped onto [0, 2^16).
    Then idx = phase >> 8, frac = phase & 255 and
    result = T[idx] + floor((T[idx + 1] - T[idx]) * frac / 256).
    """

    function: str
    kind: str
    values: tuple[int, ...]
    mult: int = 0
    mult_f: int = 0
    prim: str = ""
    shift: int = 0
    offset: int = 0


@dataclass(frozen=True)
class FNode:
    """One integer operation of a `FixedProgram` (see the module docstring for semantics)."""

    kind: str
    fmt: Fmt
    args: tuple[int, ...] = ()
    op: int | None = None  # position in the op list of the real value this node approximates
    port: tuple[int, int] | None = None  # inputs: (input index, element)
    q: int | None = None  # const
    value: float | None = None  # const: the exact real value it stands for
    prim: str = ""
    align: tuple[int, ...] = ()
    work: int = 32
    work_f: int = 0
    post: int = 0
    rounding: str = "floor"
    sign: int = 1
    lo_q: int = 0
    hi_q: int = 0
    table: TableSpec | None = None
    narrow: tuple[bool, ...] = ()  # mul: operand read as int16 (a 32-bit value that fits 16 bits)
    fits24: tuple[bool, ...] = ()  # mul m32x16: the 32-bit operand's integer fits 24 bits (`operand_bits`)
    unit: tuple[int, int] | None = None  # mul: (j, q): if operand j's integer is q (the value 1), q = sh(other)
    mag: float = 0.0  # bound on |value| the format was chosen for
    name: str = ""  # its C name: the op's name where the controller named it (u_unc, x2_next), else t<index>


@dataclass(frozen=True)
class FixedProgram:
    """A lowered step: nodes in evaluation order and where each output element comes from."""

    name: str
    nodes: tuple[FNode, ...]
    outputs: Mapping[tuple[int, int], int]  # (output index, element) -> node
    ops: OpList
    state_formats: tuple[Fmt, ...]
    input_formats: Mapping[tuple[int, int], Fmt]  # every input element read (state, signals, derived)

    def node_of_op(self) -> dict[int, int]:
        """op-list position -> the node that carries that op's value."""
        out: dict[int, int] = {}
        for i, n in enumerate(self.nodes):
            if n.op is not None and n.kind != "sat":
                out[n.op] = i
        return out

    def count(self, kind: str, prim: str | None = None) -> int:
        return sum(n.kind == kind and (prim is None or n.prim == prim) for n in self.nodes)


@dataclass
class Plan:
    """What the lowering needs besides the op list: magnitudes, word lengths, options.

    magnitude : op position -> bound on |value| of the fixed-point result (real range and
        error included); the format of the op's result is the finest that holds it.
    word : op position -> 16 or 32 (word length of the op's result); default 16.
    state_ranges : per state element (lo, hi) the stored state is saturated to.
    state_words : per state element 16 or 32.
    input_magnitude : (input index, element) -> |x| bound of the declared input range.
    input_word : (input index, element) -> 16 or 32.
    frac_drop : op position -> fraction bits to drop below the finest (to byte-align shifts).
    rounding : op position -> "floor" or "nearest" for the result's right shift.
    state_port : index of the state input; state_output : index of the state_next output.
    """

    magnitude: Mapping[int, float]
    word: dict[int, int] = field(default_factory=dict)
    state_ranges: tuple[tuple[float, float], ...] = ()
    state_words: tuple[int, ...] = ()
    input_magnitude: Mapping[tuple[int, int], float] = field(default_factory=dict)
    input_word: dict[tuple[int, int], int] = field(default_factory=dict)
    frac_drop: dict[int, int] = field(default_factory=dict)
    rounding: dict[int, str] = field(default_factory=dict)
    state_port: int = 0
    state_output: int | None = None
    state_rounding: str = "nearest"
    state_frac_cap: dict[int, int] = field(default_factory=dict)  # no finer than the value stored
    unit_ports: frozenset = frozenset()  # derived inputs in [.., 1] that may be exactly 1: products bypass them
    saturation_give: float | None = None  # see `aligned_saturation`


def operand_bits(program: "FixedProgram", n: FNode, j: int) -> int:
    """The bits product n's operand j is proven to fit (the overflow check's container): 16 for
    an int16 or a narrowed int32; 24 for an int32 whose top byte is only its sign (`fits24`: the
    same integer product, but the AVR assembly multiplies the top byte out, codegen.fixed.avr_asm);
    else 32."""
    if n.narrow[j] or program.nodes[n.args[j]].fmt.w == 16:
        return 16
    return 24 if n.fits24 and n.fits24[j] else 32


def unit_q(fmt: Fmt) -> int | None:
    """The integer of the value 1 in fmt (None if 1 does not fit). A unit port is quantised
    with this as its maximum (it is never above 1), so an integer equal to it in its bytes
    from the one holding its bit up is exactly 1."""
    return 1 << fmt.f if 0 <= fmt.f < fmt.w - 1 else None


def _sh_cost_free(s: int) -> bool:
    return s == 0


class _Lowering:
    def __init__(self, ops: OpList, plan: Plan, context: str) -> None:
        self.ops = ops
        self.plan = plan
        self.context = context
        self.nodes: list[FNode] = []
        self.of_op: dict[int, int] = {}
        self.input_formats: dict[tuple[int, int], Fmt] = {}
        self.state_formats = tuple(
            Fmt(w, min(frac_bits(max(abs(lo), abs(hi)), w), plan.state_frac_cap.get(e, 10**6)))
            for e, ((lo, hi), w) in enumerate(zip(plan.state_ranges, plan.state_words))
        )

    # ----------------------------------------------------------------- helpers
    def add(self, node: FNode) -> int:
        """Append a node the caller has just built, with its magnitude (if the caller left it 0)
        and its name t<index> filled in. The node is not yet seen by anyone, so it is completed
        in place (dataclasses.replace, a copy per node, was a third of the design search)."""
        mag = node.mag
        if mag == 0.0:
            if node.kind == "const":
                mag = abs(node.value)
            elif node.kind in ("sin", "cos", "tanh"):
                mag = 1.0
            elif node.kind == "sat":
                mag = max(abs(node.fmt.value(node.lo_q)), abs(node.fmt.value(node.hi_q)))
            elif node.kind == "state":
                mag = max(abs(v) for v in self.plan.state_ranges[node.port[1]])
            elif node.kind == "in":
                mag = self.plan.input_magnitude[node.port]
            else:
                mag = self.plan.magnitude.get(node.op, node.fmt.max_value)
        object.__setattr__(node, "mag", mag)
        object.__setattr__(node, "name", f"t{len(self.nodes)}")
        self.nodes.append(node)
        return len(self.nodes) - 1

    def fmt(self, k: int) -> Fmt:
        return self.nodes[self.of_op[k]].fmt

    def word(self, k: int) -> int:
        return self.plan.word.get(k, 16)

    def result_f(self, k: int, w: int, natural: int | None) -> int:
        f = frac_bits(self.plan.magnitude[k], w) - self.plan.frac_drop.get(k, 0)
        return f if natural is None else min(f, natural)

    def rounding(self, k: int) -> str:
        return self.plan.rounding.get(k, "floor")

    def unsupported(self, k: int, why: str) -> None:
        op = self.ops.ops[k]
        prefix = f"{self.context}: " if self.context else ""
        raise UnsupportedOpError(
            f"{prefix}fixed-point back end: node {k} ({op.kind}) of {self.ops.name}: {why};"
            f" supported: {', '.join(SUPPORTED)} (products, sums, min/max, sin/cos/tanh tables,"
            " division by a range away from 0)"
        )

    def const_node(self, value: float, w: int = 16, op: int | None = None) -> int:
        f = frac_bits(abs(value), w) - (self.plan.frac_drop.get(op, 0) if op is not None else 0)
        fmt = Fmt(w, f)
        return self.add(FNode("const", fmt, op=op, q=fmt.quantise(value), value=float(value)))

    # ----------------------------------------------------------------- lowering
    def run(self) -> FixedProgram:
        ops = self.ops
        for k, op in enumerate(ops.ops):
            if op.kind == "output":
                continue
            handler = getattr(self, f"_{op.kind}", None)
            if op.kind in ("input", "const"):
                handler = getattr(self, f"_{op.kind}")
            elif handler is None or op.kind not in SUPPORTED:
                self.unsupported(k, "operation not available in fixed point")
            self.of_op[k] = handler(k, op)
        outputs: dict[tuple[int, int], int] = {}
        for k, op in enumerate(ops.ops):
            if op.kind != "output":
                continue
            node = self.of_op[op.args[0]]
            if self.plan.state_output is not None and op.port[0] == self.plan.state_output:
                node = self._saturate(node, op.port[1], op.args[0])
            outputs[op.port] = node
        for o, e in ops.zeros:
            outputs[(o, e)] = self.const_node(0.0)
        for node, name in zip(self.nodes, self.node_names(outputs)):  # in place, as add() does
            object.__setattr__(node, "name", name)
        return FixedProgram(ops.name, tuple(self.nodes), outputs, ops, self.state_formats, dict(self.input_formats))

    def node_names(self, outputs: Mapping[tuple[int, int], int]) -> list[str]:
        """Each node's name: the name of the op whose value it carries (`Op.name`), the stored
        ESO state's saturation x<e>_stored, else t<index>; unique (codegen.c_format.unique_names)."""
        carries = {node: k for k, node in self.of_op.items()}
        wanted: list[str | None] = []
        for i, n in enumerate(self.nodes):
            name = None
            if n.kind == "sat":
                element = next(e for (o, e), node in outputs.items() if node == i)
                name = f"{STATE[element].name}_stored"
            elif i in carries and n.kind not in ("state", "in", "const"):
                name = self.ops.ops[carries[i]].name
            wanted.append(c_identifier(name, "quantity name") if name else None)
        return unique_names(wanted, [f"t{i}" for i in range(len(self.nodes))])

    def _input(self, k, op):
        i, e = op.port
        if i == self.plan.state_port:
            fmt = self.state_formats[e]
            kind = "state"
        else:
            w = self.plan.input_word.get(op.port, 16)
            fmt = Fmt(w, frac_bits(self.plan.input_magnitude[op.port], w) - self.plan.frac_drop.get(k, 0))
            kind = "in"
        self.input_formats[op.port] = fmt
        return self.add(FNode(kind, fmt, op=k, port=op.port))

    def _const(self, k, op):
        return self.const_node(op.value, self.word(k), op=k)

    def _is_const(self, k: int) -> bool:
        return self.ops.ops[k].kind == "const"

    def _additive(self, k, op, kind: str):
        a, b = op.args
        na, nb = self.of_op[a], self.of_op[b]
        fa, fb = self.nodes[na].fmt, self.nodes[nb].fmt
        w = self.word(k)
        mag = self.plan.magnitude
        m = max(mag[k], mag.get(a, 0.0), mag.get(b, 0.0))
        if w == 16:
            # a 16-bit result: align both operands to the result's format and add in 16 bits
            # when they fit (each operand rounded once instead of the sum: fewer cycles)
            f_res = self.result_f(k, 16, None)
            if fa.w == 16 and fb.w == 16 and frac_bits(max(mag.get(a, 0.0), mag.get(b, 0.0)), 16) >= f_res \
                    and f_res <= max(fa.f, fb.f):
                return self.add(FNode(kind, Fmt(16, f_res), (na, nb), op=k, align=(f_res - fa.f, f_res - fb.f),
                                      work=16, work_f=f_res, post=0, rounding=self.rounding(k)))
        f_work = min(max(fa.f, fb.f), frac_bits(m, 32))
        small = fa.w == 16 and fb.w == 16 and w == 16 and frac_bits(m, 16) >= f_work
        work = 16 if small else 32
        # a 32-bit sum that feeds products is stored using its whole container once, rather
        # than shifted again by every product
        natural = None if (w == 32 and work == 32 and self.feeds_product(k)) else f_work
        f_res = self.result_f(k, w, natural)
        return self.add(FNode(kind, Fmt(w, f_res), (na, nb), op=k, align=(f_work - fa.f, f_work - fb.f),
                              work=work, work_f=f_work, post=f_res - f_work, rounding=self.rounding(k)))

    def feeds_product(self, k: int) -> bool:
        if not hasattr(self, "_users"):
            self._users: dict[int, list[str]] = {}
            for op in self.ops.ops:
                for a in op.args:
                    self._users.setdefault(a, []).append(op.kind)
        return any(kind in ("mul", "sq") for kind in self._users.get(k, ()))

    def _add(self, k, op):
        return self._additive(k, op, "add")

    def _sub(self, k, op):
        return self._additive(k, op, "sub")

    def _extremum(self, k, op):
        a, b = op.args
        na, nb = self.of_op[a], self.of_op[b]
        fa, fb = self.nodes[na].fmt, self.nodes[nb].fmt
        w = self.word(k)
        mag = self.plan.magnitude
        m = max(mag[k], mag.get(a, 0.0), mag.get(b, 0.0))
        if w == 16 and fa.w == 16 and fb.w == 16:
            f_res = self.result_f(k, 16, None)
            if frac_bits(max(mag.get(a, 0.0), mag.get(b, 0.0)), 16) >= f_res and f_res <= max(fa.f, fb.f):
                return self.add(FNode(op.kind, Fmt(16, f_res), (na, nb), op=k, align=(f_res - fa.f, f_res - fb.f),
                                      work=16, work_f=f_res, post=0, rounding=self.rounding(k)))
        f_work = min(fa.f, fb.f) if not (self._is_const(a) or self._is_const(b)) else \
            (fb.f if self._is_const(a) else fa.f)
        f_work = min(f_work, frac_bits(m, 32))
        work = 16 if (fa.w == 16 and fb.w == 16 and w == 16 and frac_bits(m, 16) >= f_work) else 32
        f_res = self.result_f(k, w, f_work)
        return self.add(FNode(op.kind, Fmt(w, f_res), (na, nb), op=k, align=(f_work - fa.f, f_work - fb.f),
                              work=work, work_f=f_work, post=f_res - f_work, rounding=self.rounding(k)))

    _fmin = _extremum
    _fmax = _extremum

    def _neg(self, k, op):
        na = self.of_op[op.args[0]]
        f = self.nodes[na].fmt
        return self.add(FNode("neg", f, (na,), op=k, work=f.w, work_f=f.f))

    def _fabs(self, k, op):
        na = self.of_op[op.args[0]]
        f = self.nodes[na].fmt
        return self.add(FNode("fabs", f, (na,), op=k, work=f.w, work_f=f.f))

    def _twice(self, k, op):
        na = self.of_op[op.args[0]]
        f = self.nodes[na].fmt
        return self.add(FNode("scale", Fmt(f.w, f.f - 1), (na,), op=k, work=f.w, work_f=f.f - 1))

    def _power_of_two(self, value: float) -> int | None:
        if value == 0.0:
            return None
        m, e = math.frexp(abs(value))
        return e - 1 if m == 0.5 else None

    def _product(self, k, na: int, nb: int):
        """Node for the product of nodes na and nb, result of op k."""
        A, B = self.nodes[na], self.nodes[nb]
        for x, y in ((A, nb), (B, na)):
            if x.kind == "const" and x.value is not None and self._power_of_two(x.value) is not None:
                p = self._power_of_two(x.value)
                other = self.nodes[y]
                sign = -1 if x.value < 0 else 1
                return self.add(FNode("scale", Fmt(other.fmt.w, other.fmt.f - p), (y,), op=k, sign=sign,
                                      work=other.fmt.w, work_f=other.fmt.f - p))
        def operand(node: FNode) -> tuple[int, int, bool]:
            """(effective width, left shift, narrowed) of a product operand: a 32-bit value that
            fits 16 bits is read as int16; otherwise as it is. (How much of its container a value
            uses is its format's choice: sums that feed products are stored normalised, and the
            alignment search trades precision for shifts knowing that no product re-normalises.)"""
            if node.fmt.w == 32 and frac_bits(node.mag, 16) >= node.fmt.f:
                return 16, 0, True
            return node.fmt.w, 0, False

        (wa, sa, xa), (wb, sb, xb) = operand(A), operand(B)
        if wa < wb:
            na, nb, A, B = nb, na, B, A
            (wa, sa, xa), (wb, sb, xb) = (wb, sb, xb), (wa, sa, xa)
        if (wa, wb) == (16, 16):
            sa = sb = 0  # the 16 x 16 product is exact at any alignment
        prim, drop = {(16, 16): ("m16", 0), (32, 16): ("m32x16", 16), (32, 32): ("m32x32", 32)}[(wa, wb)]
        # a 32 x 16 product whose 32-bit factor has a spare top byte (e.g. a sum stored 8 bits
        # coarser for this product) is a 24 x 16 product on the AVR: two MULs fewer
        fits24 = (prim == "m32x16" and A.mag > 0 and frac_bits(A.mag, 24) >= A.fmt.f, False)
        natural = A.fmt.f + sa + B.fmt.f + sb - drop
        w = self.word(k)
        f_res = self.result_f(k, w, natural)
        unit = None
        for j, (x, y) in enumerate(((B, A), (A, B))):  # j = index of the operand that may be 1
            if x.kind == "in" and x.port in self.plan.unit_ports and unit_q(x.fmt) is not None:
                unit = (1 - j, unit_q(x.fmt))
                break
        return self.add(FNode("mul", Fmt(w, f_res), (na, nb), op=k, prim=prim, work=32, work_f=natural,
                              align=(sa, sb), narrow=(xa, xb), fits24=fits24, post=f_res - natural,
                              rounding=self.rounding(k), mag=self.plan.magnitude[k], unit=unit))

    def _mul(self, k, op):
        return self._product(k, self.of_op[op.args[0]], self.of_op[op.args[1]])

    def _sq(self, k, op):
        na = self.of_op[op.args[0]]
        return self._product(k, na, na)

    def _constpow(self, k, op):
        base, expo = op.args
        if not self._is_const(expo) or self.ops.ops[expo].value != 2.0:
            self.unsupported(k, "only the exponent 2 is available in fixed point")
        na = self.of_op[base]
        return self._product(k, na, na)

    def _div(self, k, op):
        a, b = op.args
        if self._is_const(b):
            value = 1.0 / self.ops.ops[b].value
            nc = self.const_node(value, self.plan.word.get(b, 16))
            return self._product(k, self.of_op[a], nc)
        return self._divide(k, self.of_op[a], self.of_op[b])

    def _inv(self, k, op):
        one = self.const_node(1.0, 16)
        return self._divide(k, one, self.of_op[op.args[0]])

    def _divide(self, k, na, nb):
        A, B = self.nodes[na], self.nodes[nb]
        w = self.word(k)
        mag_a = A.fmt.max_value
        shift = frac_bits(mag_a, 32) - A.fmt.f  # numerator as wide as 32 bits allow
        natural = A.fmt.f + shift - B.fmt.f
        f_res = self.result_f(k, w, natural)
        return self.add(FNode("div", Fmt(w, f_res), (na, nb), op=k, align=(shift, 0), work=32,
                              work_f=natural, post=f_res - natural, rounding="floor"))

    def _sin(self, k, op):
        return self._periodic(k, op, "sin")

    def _cos(self, k, op):
        return self._periodic(k, op, "cos")

    def _periodic(self, k, op, function):
        na = self.of_op[op.args[0]]
        A = self.nodes[na]
        turn = 2.0 ** PHASE_BITS / (2.0 * math.pi)
        mult_f = frac_bits(turn, 16)
        mult = Fmt(16, mult_f).quantise(turn)
        prim, drop = ("m16", 0) if A.fmt.w == 16 else ("m32x16", 16)
        shift = -(A.fmt.f + mult_f - drop)  # to phase units (F = 0)
        values = tuple(Fmt(16, TABLE_FRAC).quantise(math.sin(2 * math.pi * i / TABLE_N)) for i in range(TABLE_N + 1))
        table = TableSpec(function, "periodic", values, mult=mult, mult_f=mult_f, prim=prim, shift=shift,
                          offset=(1 << PHASE_BITS) // 4 if function == "cos" else 0)
        return self.add(FNode(function, Fmt(16, TABLE_FRAC), (na,), op=k, table=table, work=32,
                              work_f=TABLE_FRAC))

    def _tanh(self, k, op):
        na = self.of_op[op.args[0]]
        A = self.nodes[na]
        step_f = PHASE_BITS - int(math.log2(2 * TANH_LIMIT))  # phase units per 1.0 of x: 2^12
        shift = step_f - A.fmt.f
        values = tuple(Fmt(16, TABLE_FRAC).quantise(math.tanh(-TANH_LIMIT + 2 * TANH_LIMIT * i / TABLE_N))
                       for i in range(TABLE_N + 1))
        table = TableSpec("tanh", "saturating", values, shift=shift, offset=1 << (PHASE_BITS - 1))
        return self.add(FNode("tanh", Fmt(16, TABLE_FRAC), (na,), op=k, table=table, work=32,
                              work_f=TABLE_FRAC))

    def _saturate(self, node: int, element: int, op_k: int) -> int:
        target = self.state_formats[element]
        lo, hi = self.plan.state_ranges[element]
        src = self.nodes[node].fmt
        post = target.f - src.f
        lo_q, hi_q = aligned_saturation(math.ceil(lo * 2.0 ** target.f), math.floor(hi * 2.0 ** target.f),
                                        target.w, self.plan.saturation_give)
        return self.add(FNode("sat", target, (node,), op=op_k, work=32, work_f=target.f, post=post,
                              rounding=self.plan.state_rounding, lo_q=lo_q, hi_q=hi_q))


def aligned_saturation(lo_q: int, hi_q: int, word: int, give: float | None) -> tuple[int, int]:
    """The saturation bounds of a stored state: [lo_q, hi_q], or the largest box inside it whose
    bounds are whole multiples of the top byte's step (2^(w-8) LSB), if that gives up at most
    `give` of the box's half-width on either side. Then the top byte alone decides the
    saturation (the assembly compares one byte, not the whole word), and the state stays
    inside the declared box, which is what the error analysis assumes of it."""
    if give is None or word <= 8:
        return lo_q, hi_q
    step = 1 << (word - 8)
    a_lo, a_hi = -((-lo_q) // step) * step, (hi_q // step) * step
    if not a_lo < a_hi or max(a_lo - lo_q, hi_q - a_hi) > give * (hi_q - lo_q) / 2:
        return lo_q, hi_q
    return a_lo, a_hi


def lower(ops: OpList, plan: Plan, context: str = "") -> FixedProgram:
    """Lower `ops` (simplified) with the word lengths and magnitudes of `plan`."""
    return _Lowering(ops, plan, context).run()
