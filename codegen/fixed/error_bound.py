"""Rounding-error propagation: a sound bound on |fixed - real| for every node, over boxes.

Two analyses, both forward over a graph and vectorised over K boxes (numpy arrays (K,)):

`float32_errors(ops, intervals)` bounds how far the float32 evaluation of an op list (the
derived constants, computed by the setter in float) can be from the real value: every correctly
rounded op adds UNIT * |result|, library functions LIBM_ULPS units (the float back end's model),
errors propagate through each op by its Lipschitz bound over the op's interval.

`propagate(program, real, input_errors)` does the same for a `FixedProgram`: every node gets an
error interval E = [lo, hi] such that fixed value - real value lies in E for every point of the
box. The rules follow the integer semantics of codegen.fixed.program exactly: a right shift by
floor adds [-(2^-f_out - 2^-f_in), 0], nearest [-2^-(f_out+1), 2^-(f_out+1)]; a product adds
R_a E_b + R_b E_a + E_a E_b (interval products with the real ranges R) and the primitive's own
truncation; min/max take the hull of their operands' errors; tables add their interpolation,
entry and arithmetic errors and pass the argument's error through a Lipschitz bound; the stored
state's saturation splits into the arithmetic part and the part due to the real value leaving
the declared range ("saturation" in the report).

`overflow_checks` turns the same ranges into integer ranges of every value, working value and
aligned operand and compares them with their C containers: the no-overflow proof.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kappa.codegen.fixed.program import PHASE_BITS, TABLE_FRAC, TABLE_N, TANH_LIMIT, FixedProgram, operand_bits
from kappa.codegen.fixed.ranges import Interval
from kappa.codegen.sx_ops import OpList

UNIT32 = 2.0**-24  # float32 unit roundoff
LIBM_ULPS = 4.0  # allowance for expf, sinf, ... (as codegen.float_c)
TANH_SECOND_DERIVATIVE = 4.0 / (3.0 * math.sqrt(3.0))  # max |tanh''|


def _imul(alo, ahi, blo, bhi):
    p = np.stack([alo * blo, alo * bhi, ahi * blo, ahi * bhi])
    return p.min(axis=0), p.max(axis=0)


def _mag(lo, hi):
    return np.maximum(np.abs(lo), np.abs(hi))


def _up(x, rel=2.0**-50):
    """Round a computed bound up (the bound arithmetic itself is float64)."""
    return x * (1.0 + rel) + 1e-300


# --------------------------------------------------------------------------- float32 setter
def float32_errors(ops: OpList, intervals: list[Interval | None]) -> list[np.ndarray | None]:
    """Bound on |float32 evaluation - real value| of every op, per box (None for outputs).

    Two bounds are carried per op and the smaller one kept: an absolute bound e and a relative
    bound rho (|error| <= rho |value|), since products and quotients of values spanning decades
    (4 w / (h^4 b^2)) have small relative but large absolute errors over a box. Inputs are
    taken as exact (a tunable is the float the user set); constants carry their float32
    rounding.
    """
    err: list = [None] * len(ops.ops)
    rel: list = [None] * len(ops.ops)
    u = UNIT32
    lib = LIBM_ULPS * UNIT32
    inf = np.inf
    for k, op in enumerate(ops.ops):
        kind = op.kind
        if kind == "output":
            continue
        r = intervals[k]
        if kind == "input":
            err[k] = np.zeros_like(r.lo)
            rel[k] = np.zeros_like(r.lo)
            continue
        if kind == "const":
            d = abs(op.value - float(np.float32(op.value)))
            err[k] = np.full_like(r.lo, d)
            rel[k] = np.full_like(r.lo, d / abs(op.value) if op.value != 0 else 0.0)
            continue
        m = r.mag
        a = intervals[op.args[0]]
        ea, ra = err[op.args[0]], rel[op.args[0]]
        b = intervals[op.args[1]] if len(op.args) > 1 else None
        eb = err[op.args[1]] if len(op.args) > 1 else None
        rb = rel[op.args[1]] if len(op.args) > 1 else None
        rho = np.full_like(m, inf)
        with np.errstate(all="ignore"):
            if kind in ("add", "sub"):
                e = ea + eb
                e = e + u * (m + e)
                same = ((a.lo >= 0) & (b.lo >= 0)) | ((a.hi <= 0) & (b.hi <= 0))
                if kind == "sub":
                    same = ((a.lo >= 0) & (b.hi <= 0)) | ((a.hi <= 0) & (b.lo >= 0))
                rho = np.where(same, np.maximum(ra, rb) * (1 + u) + u, inf)
            elif kind == "mul":
                e = a.mag * eb + b.mag * ea + ea * eb
                e = e + u * (m + e)
                rho = (ra + rb + ra * rb) * (1 + u) + u
            elif kind in ("div", "inv"):
                num, den = (a, b) if kind == "div" else (None, a)
                en, ed = (ea, eb) if kind == "div" else (np.zeros_like(ea), ea)
                rn, rd = (ra, rb) if kind == "div" else (np.zeros_like(ra), ra)
                dmin = np.where(den.lo > 0, den.lo, -den.hi)
                gap = dmin - ed
                e = np.where(gap > 0, (en + m * ed) / np.where(gap > 0, gap, 1.0), inf)
                e = e + u * (m + e)
                rho = np.where(rd < 1, (rn + rd) / (1 - np.minimum(rd, 0.5)), inf) * (1 + u) + u
            elif kind in ("neg", "fabs", "assign"):
                e, rho = ea, ra
            elif kind == "twice":
                e, rho = 2.0 * ea, ra
            elif kind == "sq" or (kind == "constpow" and ops.ops[op.args[1]].value == 2.0):
                e = 2.0 * a.mag * ea + ea * ea
                e = e + u * (m + e)
                rho = (2 * ra + ra * ra) * (1 + u) + u
            elif kind == "exp":
                e = m * np.expm1(ea) + lib * m * np.exp(ea)
                rho = np.expm1(ea) * (1 + lib) + lib
            elif kind == "log":
                amin = a.lo
                e = -np.log1p(-np.minimum(ea / amin, 0.5)) + lib * (m + 1.0)
            elif kind == "sqrt":
                rho = 0.5 * ra / (1 - np.minimum(ra, 0.5)) + lib
                e = rho * m
            elif kind in ("sin", "cos", "tanh", "atan"):
                e = ea + lib * np.maximum(m, 1.0)
            elif kind in ("fmin", "fmax"):
                e = np.maximum(ea, eb)
            else:
                raise ValueError(f"float32 error model has no rule for {kind} (node {k}) in the setter")
            mmin = np.where(r.lo > 0, r.lo, np.where(r.hi < 0, -r.hi, 0.0))
            e = np.minimum(e, rho * m)
            rho = np.minimum(rho, np.where(mmin > 0, e / np.where(mmin > 0, mmin, 1.0), inf))
        if not np.all(np.isfinite(e)):
            raise ValueError(f"float32 error of node {k} ({kind}) of {ops.name} is unbounded")
        err[k] = _up(e)
        rel[k] = rho * (1 + 2.0**-50)
    return err


# --------------------------------------------------------------------------- fixed point
@dataclass
class NodeErrors:
    """Per node: error interval (lo, hi) arrays (K,), and for `sat` nodes the split."""

    lo: list[np.ndarray]
    hi: list[np.ndarray]
    saturation: dict[int, tuple[np.ndarray, np.ndarray]]  # sat node -> part due to the clamp
    real: list[Interval]  # real range of each node (per box)

    def bound(self, i: int) -> np.ndarray:
        return np.maximum(np.abs(self.lo[i]), np.abs(self.hi[i]))

    def arithmetic_bound(self, i: int) -> np.ndarray:
        """|error| without the saturation part (sat nodes), else the bound."""
        if i in self.saturation:
            s_lo, s_hi = self.saturation[i]
            return np.maximum(np.abs(self.lo[i] - s_lo), np.abs(self.hi[i] - s_hi))
        return self.bound(i)


def _shift_error(f_in: int, f_out: int, rounding: str, k: int):
    """Error interval of shifting a value from f_in to f_out fraction bits (lo, hi scalars)."""
    if f_out >= f_in:
        return 0.0, 0.0
    lsb_out, lsb_in = math.ldexp(1.0, -f_out), math.ldexp(1.0, -f_in)
    if rounding == "nearest":
        return -0.5 * lsb_out, 0.5 * lsb_out - lsb_in
    return -(lsb_out - lsb_in), 0.0


def node_real_ranges(program: FixedProgram, op_intervals: list[Interval | None]) -> list[Interval]:
    """Real range of every node: the op's interval, or the constant's value."""
    k = op_intervals[next(i for i, v in enumerate(op_intervals) if v is not None)].lo.shape
    out = []
    for n in program.nodes:
        if n.kind == "const" and (n.op is None or n.value is not None):
            v = np.full(k, n.value)
            out.append(Interval(v, v.copy()))
        else:
            out.append(op_intervals[n.op])
    return out


def propagate(
    program: FixedProgram,
    op_intervals: list[Interval | None],
    input_errors: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] | None = None,
    exact_nodes: frozenset[int] | set = frozenset(),
    isolate: bool = False,
) -> NodeErrors:
    """Error interval of every node of `program` over the boxes of `op_intervals`.

    op_intervals : evaluate_intervals() of program.ops over K boxes (the real ranges).
    input_errors : (input index, element) -> (lo, hi) of fixed input - real input (derived
        constants: float32 + quantisation; float API inputs: the conversion). Missing: exact.
    exact_nodes : nodes whose value is taken as exact for their consumers (the applied torque
        when bounding what the ESO update alone adds).
    isolate : each node's own rounding only (its operands taken as exact): what one node adds,
        for the drift analysis that follows each rounding through its own path.
    """
    real = node_real_ranges(program, op_intervals)
    shape = real[0].lo.shape
    zero = np.zeros(shape)
    input_errors = input_errors or {}
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    saturation: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def err(j: int) -> tuple[np.ndarray, np.ndarray]:
        return (zero, zero) if isolate else (lo[j], hi[j])

    for i, n in enumerate(program.nodes):
        kind = n.kind
        if kind in ("state", "in"):
            e = input_errors.get(n.port)
            lo.append(zero.copy() if e is None else np.broadcast_to(e[0], shape).astype(float))
            hi.append(zero.copy() if e is None else np.broadcast_to(e[1], shape).astype(float))
            continue
        if kind == "const":
            d = 0.0 if i in exact_nodes else n.fmt.value(n.q) - n.value
            lo.append(np.full(shape, d))
            hi.append(np.full(shape, d))
            continue
        a = n.args[0]
        A = program.nodes[a]
        ea = err(a)
        if len(n.args) > 1:
            b = n.args[1]
            B = program.nodes[b]
            eb = err(b)
        if kind in ("add", "sub", "fmin", "fmax"):
            sa = _shift_error(A.fmt.f, n.work_f, "floor", i)
            sb = _shift_error(B.fmt.f, n.work_f, "floor", i)
            xa = (ea[0] + sa[0], ea[1] + sa[1])
            xb = (eb[0] + sb[0], eb[1] + sb[1])
            if kind == "add":
                e = (xa[0] + xb[0], xa[1] + xb[1])
            elif kind == "sub":
                e = (xa[0] - xb[1], xa[1] - xb[0])
            else:
                e = (np.minimum(xa[0], xb[0]), np.maximum(xa[1], xb[1]))
        elif kind == "mul":
            ra, rb = real[a], real[b]
            p1 = _imul(ra.lo, ra.hi, eb[0], eb[1])
            p2 = _imul(rb.lo, rb.hi, ea[0], ea[1])
            p3 = _imul(ea[0], ea[1], eb[0], eb[1])
            e = (p1[0] + p2[0] + p3[0], p1[1] + p2[1] + p3[1])
            f_exact = A.fmt.f + B.fmt.f + n.align[0] + n.align[1]
            if n.prim == "m32x16":
                e = (e[0] - (math.ldexp(1.0, -n.work_f) - math.ldexp(1.0, -f_exact)), e[1])
            elif n.prim == "m32x32":
                e = (e[0] - 3.0 * math.ldexp(1.0, -n.work_f), e[1])
            if n.unit is not None:
                # bypass when operand j is exactly 1: fixed = other, real = c * other with
                # 1 - c = E_c, so the error is E_other + R_other E_c plus the shift's rounding
                j = n.unit[0]
                o, c = n.args[1 - j], n.args[j]
                ro = real[o]
                (eo_lo, eo_hi), (ec_lo, ec_hi) = err(o), err(c)
                pc = _imul(ro.lo, ro.hi, ec_lo, ec_hi)
                sb = _shift_error(program.nodes[o].fmt.f, n.fmt.f, n.rounding, i)
                s = _shift_error(n.work_f, n.fmt.f, n.rounding, i)
                e = (np.minimum(e[0] + s[0], eo_lo + pc[0] + sb[0]), np.maximum(e[1] + s[1], eo_hi + pc[1] + sb[1]))
                lo.append(_down(np.broadcast_to(e[0], shape).astype(float)))
                hi.append(_up(np.broadcast_to(e[1], shape).astype(float)))
                continue
        elif kind == "scale":
            c = n.sign * math.ldexp(1.0, A.fmt.f - n.fmt.f)
            e = (c * ea[0], c * ea[1]) if c > 0 else (c * ea[1], c * ea[0])
        elif kind == "neg":
            e = (-ea[1], -ea[0])
        elif kind == "fabs":
            m = np.maximum(np.abs(ea[0]), np.abs(ea[1]))
            ra = real[a]
            pos, negv = ra.lo > m, ra.hi < -m
            e = (np.where(pos, ea[0], np.where(negv, -ea[1], -m)), np.where(pos, ea[1], np.where(negv, -ea[0], m)))
        elif kind == "div":
            ra, rb = real[a], real[b]
            num = (_imul(ea[0], ea[1], rb.lo, rb.hi), _imul(ra.lo, ra.hi, eb[0], eb[1]))
            nlo, nhi = num[0][0] - num[1][1], num[0][1] - num[1][0]
            dlo, dhi = _imul(rb.lo, rb.hi, rb.lo + eb[0], rb.hi + eb[1])
            if np.any((dlo <= 0) & (dhi >= 0)):
                raise ValueError(f"node {i} (div): the divisor's error reaches 0; no bound")
            q = np.stack([nlo / dlo, nlo / dhi, nhi / dlo, nhi / dhi])
            t = math.ldexp(1.0, -n.work_f)
            e = (q.min(axis=0) - t, q.max(axis=0) + t)
        elif kind in ("sin", "cos", "tanh"):
            m = _table_error(n, A, ea, real[a])
            e = (-m, m)
        elif kind == "sat":
            s = _shift_error(A.fmt.f, n.fmt.f, n.rounding, i)
            x = (np.minimum(ea[0] + s[0], 0.0), np.maximum(ea[1] + s[1], 0.0))
            r = real[i]
            box_lo, box_hi = n.fmt.value(n.lo_q), n.fmt.value(n.hi_q)
            clamp = (np.minimum(0.0, box_hi - r.hi), np.maximum(0.0, box_lo - r.lo))
            saturation[i] = clamp
            lo.append(_down(x[0] + clamp[0]))
            hi.append(_up(x[1] + clamp[1]))
            continue
        else:  # pragma: no cover
            raise NotImplementedError(kind)
        if kind not in ("sin", "cos", "tanh", "scale", "neg", "fabs"):
            s = _shift_error(n.work_f, n.fmt.f, n.rounding, i)
            e = (e[0] + s[0], e[1] + s[1])
        lo.append(_down(np.broadcast_to(e[0], shape).astype(float)))
        hi.append(_up(np.broadcast_to(e[1], shape).astype(float)))
        if i in exact_nodes:
            lo[-1], hi[-1] = np.zeros(shape), np.zeros(shape)
    return NodeErrors(lo, hi, saturation, real)


def _down(x):
    return np.where(x < 0, x * (1.0 + 2.0**-50), x * (1.0 - 2.0**-50)) - 1e-300


def _table_error(n, A, ea, ra: Interval) -> np.ndarray:
    """|table(fixed argument) - f(real argument)| bound (symmetric)."""
    t = n.table
    emag = np.maximum(np.abs(ea[0]), np.abs(ea[1]))
    entries = 0.5 * math.ldexp(1.0, -TABLE_FRAC)
    arithmetic = math.ldexp(1.0, -TABLE_FRAC)
    if t.kind == "periodic":
        turn = 2.0 ** PHASE_BITS / (2.0 * math.pi)
        mq = t.mult * math.ldexp(1.0, -t.mult_f)
        # phase error in phase units: argument error, constant quantisation, one floor
        phase = emag * mq + ra.mag * abs(mq - turn) + 1.0
        arg = phase / turn
        step = 2.0 * math.pi / TABLE_N
        interp = step * step / 8.0
    else:
        floor = math.ldexp(1.0, -(PHASE_BITS - int(math.log2(2 * TANH_LIMIT)))) if t.shift < 0 else 0.0
        arg = emag + floor
        step = 2.0 * TANH_LIMIT / TABLE_N
        interp = step * step / 8.0 * TANH_SECOND_DERIVATIVE
        top = TANH_LIMIT - math.ldexp(1.0, -(PHASE_BITS - int(math.log2(2 * TANH_LIMIT))))
        arg = arg + (1.0 - math.tanh(top))
    return _up(arg + interp + entries + arithmetic)


# --------------------------------------------------------------------------- overflow proof
@dataclass(frozen=True)
class ContainerCheck:
    """The largest |integer| a container can see over all boxes, and its limit."""

    node: int
    what: str
    peak: float
    limit: int

    @property
    def ok(self) -> bool:
        return self.peak <= self.limit

    @property
    def headroom_bits(self) -> float:
        return math.log2(self.limit / self.peak) if self.peak > 0 else math.inf


@dataclass(frozen=True)
class ShiftCheck:
    """One constant shift of the generated C: by `bits` (> 0 left, < 0 right) on a `width`-bit
    value. C leaves a shift by the width of its operand or more undefined (and the proof's
    integer model would no longer be the C's), so every shift must be shorter than that."""

    node: int
    what: str
    bits: int
    width: int

    @property
    def ok(self) -> bool:
        return abs(self.bits) < self.width


def shift_checks(program: FixedProgram) -> list[ShiftCheck]:
    """Every constant shift codegen.fixed.fixed_c emits for `program`, with its container."""
    out: list[ShiftCheck] = []
    for i, n in enumerate(program.nodes):
        if n.kind in ("add", "sub", "fmin", "fmax"):
            out += [ShiftCheck(i, f"operand {j} aligned", s, n.work) for j, s in enumerate(n.align) if s]
        elif n.kind == "mul":
            out += [ShiftCheck(i, f"product operand {j} aligned", s, 16 if operand_bits(program, n, j) == 16 else 32)
                    for j, s in enumerate(n.align) if s]
            if n.unit is not None:
                j = n.unit[0]
                other = program.nodes[n.args[1 - j]]
                out.append(ShiftCheck(i, "product bypass (x * 1)", n.fmt.f - other.fmt.f, max(n.fmt.w, other.fmt.w)))
        elif n.kind == "div" and n.align[0]:
            out.append(ShiftCheck(i, "numerator aligned", n.align[0], 32))
        elif n.kind in ("sin", "cos", "tanh") and n.table.shift:
            out.append(ShiftCheck(i, "table phase", n.table.shift, 32))
        if n.kind in ("add", "sub", "fmin", "fmax", "mul", "div", "sat") and n.post:
            out.append(ShiftCheck(i, "result", n.post, n.work))
    return out


def value_intervals(program: FixedProgram, errors: NodeErrors) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per node, (lo, hi) over the boxes holding its fixed-point value: its real range plus its
    error interval, and for fmin / fmax also the min / max of its operands' intervals (then its
    own rounding), whichever is tighter. A clamp's fixed value never leaves its fixed bounds,
    while real + error can: the error's extremes come with real values away from the bound
    (the torque clamp: +-0.98 + the 0.037 N m error bound over the box, against +-0.98 + 2^-15)."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for i, n in enumerate(program.nodes):
        r = errors.real[i]
        lo, hi = r.lo + errors.lo[i], r.hi + errors.hi[i]
        if n.kind in ("fmin", "fmax"):
            pick = np.minimum if n.kind == "fmin" else np.maximum
            (alo, ahi), (blo, bhi) = (out[a] for a in n.args)
            sa, sb = (_shift_error(program.nodes[a].fmt.f, n.work_f, "floor", i) for a in n.args)
            s = _shift_error(n.work_f, n.fmt.f, n.rounding, i)
            lo = np.maximum(lo, _down(pick(alo + sa[0], blo + sb[0]) + s[0]))
            hi = np.minimum(hi, _up(pick(ahi, bhi) + s[1]))
        out.append((lo, hi))
    return out


def overflow_checks(program: FixedProgram, errors: NodeErrors) -> list[ContainerCheck]:
    """Integer range of every value / working value / aligned operand vs its container."""
    checks: list[ContainerCheck] = []
    values = value_intervals(program, errors)

    def peak(i: int, f: int) -> float:
        vlo, vhi = values[i]
        if program.nodes[i].kind == "sat":
            n = program.nodes[i]
            return float(max(abs(n.lo_q), abs(n.hi_q)))
        return float(np.max(_mag(vlo, vhi))) * math.ldexp(1.0, f) * (1.0 + 2.0**-40)

    for i, n in enumerate(program.nodes):
        if n.kind in ("state", "in", "const"):
            v = abs(n.q) if n.kind == "const" else peak(i, n.fmt.f)
            checks.append(ContainerCheck(i, "value", v, n.fmt.qmax))
            continue
        if n.kind in ("add", "sub", "fmin", "fmax"):
            for j, a in enumerate(n.args):
                checks.append(ContainerCheck(i, f"operand {j} aligned", peak(a, n.work_f), (1 << (n.work - 1)) - 1))
            checks.append(ContainerCheck(i, "working value", peak(i, n.work_f) + 1, (1 << (n.work - 1)) - 1))
        if n.kind == "mul":
            for j, a in enumerate(n.args):
                wj = operand_bits(program, n, j)
                checks.append(ContainerCheck(i, f"product operand {j}" + (" (24 bits)" if wj == 24 else ""),
                                             peak(a, program.nodes[a].fmt.f + n.align[j]), (1 << (wj - 1)) - 1))
            checks.append(ContainerCheck(i, f"product ({n.prim})", peak(i, n.work_f) + 4, (1 << 31) - 1))
        if n.kind == "div":
            checks.append(ContainerCheck(i, "shifted numerator", peak(n.args[0], program.nodes[n.args[0]].fmt.f
                                                                        + n.align[0]), (1 << 31) - 1))
        if n.post < 0 and n.rounding == "nearest" and n.kind != "sat":
            checks.append(ContainerCheck(i, "rounding offset", peak(i, n.work_f) + (1 << (-n.post - 1)),
                                         (1 << (n.work - 1)) - 1))
        if n.kind == "sat":
            src = program.nodes[n.args[0]]
            if n.post < 0 and n.rounding == "nearest":
                checks.append(ContainerCheck(i, "rounding offset", peak(n.args[0], src.fmt.f) + (1 << (-n.post - 1)),
                                             (1 << 31) - 1))
        checks.append(ContainerCheck(i, "value", peak(i, n.fmt.f), n.fmt.qmax))
        # a right shift by 8k + b (b >= 5) done as a left shift by 8 - b first (fixed_c): the
        # shifted working value must fit too
        s = -n.post
        if n.kind not in ("sat", "sin", "cos", "tanh", "scale", "neg", "fabs") and s > 0 and s % 8 >= 5:
            from kappa.codegen.fixed.fixed_c import headroom

            bits = 8 - s % 8
            if headroom(n, n.work_f, n.work) >= bits:
                extra = (1 << (-n.post - 1)) if n.rounding == "nearest" else 0
                checks.append(ContainerCheck(i, f"working value shifted left by {bits}",
                                             (peak(i, n.work_f) + extra + 1) * 2.0**bits, (1 << (n.work - 1)) - 1))
    return checks
