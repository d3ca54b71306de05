"""Range analysis over an `OpList`: sound interval arithmetic, vectorised over many boxes.

`evaluate_intervals(ops, boxes)` propagates closed intervals [lo, hi] through every op of an
`codegen.sx_ops.OpList`, for K boxes at once (numpy arrays of shape (K,)). Every result is
rounded outward (one float64 ulp for + - * /, `_LIB_ULPS` for library functions), so each
interval contains every value the real-valued op can take on its box.

Plain intervals lose correlations: a symbol that appears several times (h in 2 / (b h^2) and
2 / (b h), Ts and exp(-Ts/eps) in the observer gains) makes the result too wide. The remedy used
here is subdivision: `bisect_range` runs a branch-and-bound bisection of the input box until the
enclosure of the minimum and maximum of each output is within a tolerance of values actually
attained at sample points, and `tunable_partition` splits a tunable box into sub-boxes whose
union is the box (every later analysis runs per sub-box, so correlated derived constants stay
consistent with each other).

An interval that is not finite, a divisor or an argument of 1/x, log, sqrt, ... whose range
touches the pole, raises `RangeError`, naming the node (its position, kind and the expression it
computes) and its range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from kappa.codegen.errors import SpecError
from kappa.codegen.sx_ops import KIND_BY_NAME, OpList

#: outward widening of library functions, in ulps (numpy's libm is within 1-2 ulps)
_LIB_ULPS = 4
_INF = np.inf


class RangeError(SpecError):
    """A range that cannot be proven bounded (or a pole inside a range), naming the node."""


@dataclass(frozen=True)
class Interval:
    """Intervals [lo, hi] for K boxes (arrays of shape (K,)); scalars broadcast."""

    lo: np.ndarray
    hi: np.ndarray

    @staticmethod
    def point(value: float, k: int = 1) -> "Interval":
        v = np.full(k, float(value))
        return Interval(v, v.copy())

    @property
    def mag(self) -> np.ndarray:
        """max |x| over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def hull(self) -> tuple[float, float]:
        return float(np.min(self.lo)), float(np.max(self.hi))

    def contains_zero(self) -> np.ndarray:
        return (self.lo <= 0.0) & (self.hi >= 0.0)


def _down(x):
    return np.nextafter(x, -_INF)


def _up(x):
    return np.nextafter(x, _INF)


def _widen(lo, hi, ulps: int = 1):
    """Outward rounding; an exact +0 lower end (or -0 upper end) stays: it is not rounded."""
    keep_lo = (lo == 0.0) & ~np.signbit(lo)
    keep_hi = (hi == 0.0) & np.signbit(hi)
    for _ in range(ulps):
        lo, hi = _down(lo), _up(hi)
    return np.where(keep_lo, 0.0, lo), np.where(keep_hi, 0.0, hi)


def _mul(alo, ahi, blo, bhi):
    with np.errstate(invalid="ignore"):
        p = np.stack([alo * blo, alo * bhi, ahi * blo, ahi * bhi])
    p = np.where(np.isnan(p), 0.0, p)  # 0 * inf cannot occur for finite ranges
    return _widen(p.min(axis=0), p.max(axis=0))


def _monotone(fn, lo, hi, increasing=True, ulps=_LIB_ULPS):
    with np.errstate(all="ignore"):
        a, b = fn(lo), fn(hi)
    if not increasing:
        a, b = b, a
    return _widen(a, b, ulps)


def _periodic_extrema(lo, hi, phase: float):
    """sin(x + phase) over [lo, hi]: exact extrema from the critical points inside."""
    with np.errstate(all="ignore"):
        a, b = np.sin(lo + phase), np.sin(hi + phase)
    low, high = np.minimum(a, b), np.maximum(a, b)
    # maxima of sin(x + phase) at x = pi/2 - phase + 2 k pi, minima at -pi/2 - phase + 2 k pi
    k_max = np.ceil((lo + phase - math.pi / 2) / (2 * math.pi))
    has_max = (math.pi / 2 - phase + 2 * math.pi * k_max) <= hi
    k_min = np.ceil((lo + phase + math.pi / 2) / (2 * math.pi))
    has_min = (-math.pi / 2 - phase + 2 * math.pi * k_min) <= hi
    wide = (hi - lo) >= 2 * math.pi
    high = np.where(has_max | wide, 1.0, high)
    low = np.where(has_min | wide, -1.0, low)
    lo2, hi2 = _widen(low, high, _LIB_ULPS)
    return np.maximum(lo2, -1.0), np.minimum(hi2, 1.0)


class _Context:
    """Names of inputs and a text of each node's expression, for error messages."""

    def __init__(self, ops: OpList, names: Mapping[tuple[int, int], str] | None, context: str):
        self.ops = ops
        self.names = dict(names or {})
        self.context = context

    def input_name(self, port) -> str:
        if port in self.names:
            return self.names[port]
        i, e = port
        p = self.ops.inputs[i]
        return p.name if p.size == 1 else f"{p.name}[{e}]"

    def expression(self, k: int, depth: int = 4) -> str:
        op = self.ops.ops[k]
        if op.kind == "input":
            return self.input_name(op.port)
        if op.kind == "const":
            return f"{op.value:.6g}"
        if depth == 0:
            return f"t{k}"
        args = ", ".join(self.expression(a, depth - 1) for a in op.args)
        return f"{op.kind}({args})"

    def feeds(self, k: int) -> list[str]:
        depends = [False] * len(self.ops.ops)
        depends[k] = True
        out = []
        for i, op in enumerate(self.ops.ops):
            if i > k and any(depends[a] for a in op.args):
                depends[i] = True
                if op.kind == "output":
                    o, e = op.port
                    p = self.ops.outputs[o]
                    out.append(p.name if p.size == 1 else f"{p.name}[{e}]")
        return list(dict.fromkeys(out))

    def fail(self, k: int, what: str, rng: tuple[float, float]) -> None:
        op = self.ops.ops[k]
        prefix = f"{self.context}: " if self.context else ""
        feeds = self.feeds(k)
        raise RangeError(
            f"{prefix}range analysis of {self.ops.name}: node {k} ({op.kind}) = {self.expression(k)}"
            f" {what} [{rng[0]:.6g}, {rng[1]:.6g}]"
            + (f" (feeds {', '.join(feeds)})" if feeds else "")
            + "; the fixed-point back end needs every range bounded and every divisor away from 0"
        )


def evaluate_intervals(
    ops: OpList,
    boxes: Mapping[tuple[int, int], tuple[np.ndarray, np.ndarray]],
    names: Mapping[tuple[int, int], str] | None = None,
    context: str = "",
) -> list[Interval | None]:
    """Interval of every op over each of K boxes.

    boxes : (input index, element) -> (lo, hi), arrays of shape (K,) or scalars. Every input
        element the ops read must have a finite interval.
    names : optional (input index, element) -> display name for error messages.
    Returns one Interval per op (None for "output" ops).
    """
    ctx = _Context(ops, names, context)
    k_boxes = max([np.size(lo) for lo, _ in boxes.values()] + [1])
    shape = (k_boxes,)
    vals: list[Interval | None] = [None] * len(ops.ops)
    for k, op in enumerate(ops.ops):
        kind = op.kind
        if kind == "output":
            continue
        if kind == "input":
            if op.port not in boxes:
                ctx.fail(k, "has no declared range", (-math.inf, math.inf))
            lo, hi = boxes[op.port]
            lo = np.broadcast_to(np.asarray(lo, dtype=float), shape).copy()
            hi = np.broadcast_to(np.asarray(hi, dtype=float), shape).copy()
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                ctx.fail(k, "is an unbounded input: range", (float(np.min(lo)), float(np.max(hi))))
            if np.any(lo > hi):
                ctx.fail(k, "has an empty range", (float(np.min(lo)), float(np.max(hi))))
            vals[k] = Interval(lo, hi)
            continue
        if kind == "const":
            vals[k] = Interval(np.full(shape, op.value), np.full(shape, op.value))
            continue
        a = vals[op.args[0]]
        b = vals[op.args[1]] if len(op.args) > 1 else None
        lo, hi = _apply(kind, a, b, k, ctx, op)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            ctx.fail(k, "has an unbounded range", (float(np.nanmin(lo)), float(np.nanmax(hi))))
        vals[k] = Interval(lo, hi)
    return vals


def _apply(kind, a: Interval, b: Interval | None, k, ctx: _Context, op):
    if kind == "assign":
        return a.lo, a.hi
    if kind == "add":
        return _widen(a.lo + b.lo, a.hi + b.hi)
    if kind == "sub":
        return _widen(a.lo - b.hi, a.hi - b.lo)
    if kind == "mul":
        return _mul(a.lo, a.hi, b.lo, b.hi)
    if kind in ("div", "inv"):
        num, den = (a, b) if kind == "div" else (None, a)
        if np.any(den.contains_zero()):
            bad = den.contains_zero()
            ctx.fail(op.args[1] if kind == "div" else op.args[0],
                     f"is the divisor of node {k} ({kind}) and its range contains 0:",
                     (float(np.min(den.lo[bad])), float(np.max(den.hi[bad]))))
        rlo, rhi = _widen(1.0 / den.hi, 1.0 / den.lo)
        if num is None:
            return rlo, rhi
        return _mul(num.lo, num.hi, rlo, rhi)
    if kind == "neg":
        return -a.hi, -a.lo
    if kind == "twice":
        return 2.0 * a.lo, 2.0 * a.hi
    if kind == "sq" or (kind == "constpow" and _const_exponent(ctx, op) == 2.0):
        return _sq(a)
    if kind == "constpow":
        n = _const_exponent(ctx, op)
        return _power(a, n, k, ctx)
    if kind == "pow":
        if np.any(a.lo <= 0.0):
            ctx.fail(op.args[0], f"is the base of node {k} (pow) and is not > 0: range", a.hull())
        llo, lhi = _monotone(np.log, a.lo, a.hi)
        plo, phi = _mul(llo, lhi, b.lo, b.hi)
        return _monotone(np.exp, plo, phi)
    if kind == "sqrt":
        if np.any(a.lo < 0.0):
            ctx.fail(op.args[0], f"is the argument of node {k} (sqrt) and has negative values: range", a.hull())
        lo, hi = _monotone(np.sqrt, a.lo, a.hi)
        return np.maximum(lo, 0.0), hi
    if kind == "exp":
        lo, hi = _monotone(np.exp, a.lo, a.hi)
        return np.maximum(lo, 0.0), hi
    if kind == "log":
        if np.any(a.lo <= 0.0):
            ctx.fail(op.args[0], f"is the argument of node {k} (log) and is not > 0: range", a.hull())
        return _monotone(np.log, a.lo, a.hi)
    if kind == "sin":
        return _periodic_extrema(a.lo, a.hi, 0.0)
    if kind == "cos":
        return _periodic_extrema(a.lo, a.hi, math.pi / 2)
    if kind == "tan":
        # a pole at pi/2 + k pi inside the range is unbounded
        k_pole = np.ceil((a.lo - math.pi / 2) / math.pi)
        if np.any(math.pi / 2 + k_pole * math.pi <= a.hi):
            ctx.fail(op.args[0], f"is the argument of node {k} (tan) and contains a pole: range", a.hull())
        return _monotone(np.tan, a.lo, a.hi)
    if kind in ("tanh", "atan", "sinh", "floor", "ceil", "sign"):
        fn = {"tanh": np.tanh, "atan": np.arctan, "sinh": np.sinh,
              "floor": np.floor, "ceil": np.ceil, "sign": np.sign}[kind]
        return _monotone(fn, a.lo, a.hi, ulps=_LIB_ULPS if kind in ("tanh", "atan", "sinh") else 0)
    if kind == "cosh":
        m = a.mag
        mn = np.where(a.contains_zero(), 0.0, np.minimum(np.abs(a.lo), np.abs(a.hi)))
        return _monotone(np.cosh, mn, m)
    if kind in ("asin", "acos"):
        if np.any(a.lo < -1.0) or np.any(a.hi > 1.0):
            ctx.fail(op.args[0], f"is the argument of node {k} ({kind}) and leaves [-1, 1]: range", a.hull())
        fn = np.arcsin if kind == "asin" else np.arccos
        return _monotone(fn, a.lo, a.hi, increasing=(kind == "asin"))
    if kind == "atan2":
        return _widen(np.full_like(a.lo, -math.pi), np.full_like(a.lo, math.pi))
    if kind == "fabs":
        lo = np.where(a.contains_zero(), 0.0, np.minimum(np.abs(a.lo), np.abs(a.hi)))
        return lo, a.mag
    if kind == "fmin":
        return np.minimum(a.lo, b.lo), np.minimum(a.hi, b.hi)
    if kind == "fmax":
        return np.maximum(a.lo, b.lo), np.maximum(a.hi, b.hi)
    if kind in ("lt", "le", "eq", "ne"):
        true = {"lt": a.hi < b.lo, "le": a.hi <= b.lo, "eq": (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo),
                "ne": (a.hi < b.lo) | (b.hi < a.lo)}[kind]
        false = {"lt": a.lo >= b.hi, "le": a.lo > b.hi, "eq": (a.hi < b.lo) | (b.hi < a.lo),
                 "ne": (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)}[kind]
        return np.where(true, 1.0, 0.0), np.where(false, 0.0, 1.0)
    if kind == "not":
        zero = (a.lo == 0.0) & (a.hi == 0.0)
        nonzero = ~a.contains_zero()
        return np.where(zero, 1.0, 0.0), np.where(nonzero, 0.0, 1.0)
    if kind in ("and", "or"):
        an, bn = ~a.contains_zero(), ~b.contains_zero()
        az, bz = (a.lo == 0) & (a.hi == 0), (b.lo == 0) & (b.hi == 0)
        if kind == "and":
            return np.where(an & bn, 1.0, 0.0), np.where(az | bz, 0.0, 1.0)
        return np.where(an | bn, 1.0, 0.0), np.where(az & bz, 0.0, 1.0)
    if kind == "if_else_zero":
        taken = ~a.contains_zero()
        never = (a.lo == 0.0) & (a.hi == 0.0)
        lo = np.where(taken, b.lo, np.where(never, 0.0, np.minimum(b.lo, 0.0)))
        hi = np.where(taken, b.hi, np.where(never, 0.0, np.maximum(b.hi, 0.0)))
        return lo, hi
    ctx.fail(k, f"is an operation ({kind}) the range analysis does not know: range", (-math.inf, math.inf))


def _const_exponent(ctx: _Context, op) -> float:
    e = ctx.ops.ops[op.args[1]]
    if e.kind != "const":
        return math.nan
    return float(e.value)


def _sq(a: Interval):
    lo2, hi2 = a.lo * a.lo, a.hi * a.hi
    lo = np.where(a.contains_zero(), 0.0, np.minimum(lo2, hi2))
    lo, hi = _widen(lo, np.maximum(lo2, hi2))
    return np.maximum(lo, 0.0), hi


def _power(a: Interval, n: float, k: int, ctx: _Context):
    if n == round(n) and abs(n) <= 64:
        n = int(n)
        if n == 0:
            return np.ones_like(a.lo), np.ones_like(a.lo)
        if n < 0:
            if np.any(a.contains_zero()):
                ctx.fail(ctx.ops.ops[k].args[0], f"is the base of node {k} (x^{n}) and contains 0: range", a.hull())
            lo, hi = _power(a, -n, k, ctx)
            return _widen(1.0 / hi, 1.0 / lo) if np.all(lo > 0) else _widen(
                np.minimum(1.0 / lo, 1.0 / hi), np.maximum(1.0 / lo, 1.0 / hi))
        plo, phi = a.lo ** n, a.hi ** n
        if n % 2 == 0:
            lo = np.where(a.contains_zero(), 0.0, np.minimum(plo, phi))
            return _widen(lo, np.maximum(plo, phi), 2 * n)
        return _widen(plo, phi, 2 * n)
    if np.any(a.lo < 0.0):
        ctx.fail(ctx.ops.ops[k].args[0], f"is the base of node {k} (x^{n:g}) and has negative values: range", a.hull())
    with np.errstate(divide="ignore"):
        lo, hi = a.lo ** n, a.hi ** n
    if n < 0:
        lo, hi = hi, lo
    return _widen(lo, hi, _LIB_ULPS)


# --------------------------------------------------------------------------- subdivision
@dataclass(frozen=True)
class Box:
    """An axis-aligned box over named dimensions: name -> (lo, hi), arrays of shape (K,)."""

    lo: dict[str, np.ndarray]
    hi: dict[str, np.ndarray]

    @property
    def size(self) -> int:
        return len(next(iter(self.lo.values()))) if self.lo else 1

    @staticmethod
    def of(bounds: Mapping[str, tuple[float, float]]) -> "Box":
        return Box({n: np.array([float(b[0])]) for n, b in bounds.items()},
                   {n: np.array([float(b[1])]) for n, b in bounds.items()})

    def take(self, index) -> "Box":
        return Box({n: v[index] for n, v in self.lo.items()}, {n: v[index] for n, v in self.hi.items()})

    def concat(self, other: "Box") -> "Box":
        return Box({n: np.concatenate([v, other.lo[n]]) for n, v in self.lo.items()},
                   {n: np.concatenate([v, other.hi[n]]) for n, v in self.hi.items()})

    def midpoint(self) -> dict[str, np.ndarray]:
        return {n: _split_point(self.lo[n], self.hi[n]) for n in self.lo}

    def bisect(self, dims: Sequence[str]) -> "Box":
        """Split each box in two along its relatively widest dimension among `dims`."""
        if not dims:
            return self
        widths = np.stack([_relative_width(self.lo[d], self.hi[d]) for d in dims])
        which = np.argmax(widths, axis=0)
        left_lo, left_hi = dict(self.lo), dict(self.hi)
        right_lo, right_hi = dict(self.lo), dict(self.hi)
        for j, d in enumerate(dims):
            cut = which == j
            mid = _split_point(self.lo[d], self.hi[d])
            left_hi[d] = np.where(cut, mid, self.hi[d])
            right_lo[d] = np.where(cut, mid, self.lo[d])
        return Box(left_lo, left_hi).concat(Box(right_lo, right_hi))


def _relative_width(lo, hi):
    """Width used to pick the split: logarithmic for positive ranges spanning decades."""
    positive = lo > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        logw = np.where(positive, np.log(np.where(positive, hi / lo, 1.0)), 0.0)
    span = hi - lo
    return np.where(positive & (hi > 2 * lo), logw, span / np.maximum(np.abs(hi) + np.abs(lo), 1e-300))


def _split_point(lo, hi):
    geometric = (lo > 0) & (hi > 2 * lo)
    with np.errstate(invalid="ignore"):
        geo = np.sqrt(np.where(geometric, lo * hi, 1.0))
    return np.where(geometric, geo, 0.5 * (lo + hi))


def tunable_partition(bounds: Mapping[str, tuple[float, float]], splits: Mapping[str, int]) -> Box:
    """A grid partition of the tunable box: `splits[name]` cells along each named dimension.

    Positive ranges spanning more than a factor of 2 are split geometrically (the derived
    constants are powers of h, eps and Ts). Cells share their faces, so the union is the box.
    """
    edges = {}
    for name, (lo, hi) in bounds.items():
        n = int(splits.get(name, 1)) if hi > lo else 1
        if lo > 0 and hi > 2 * lo:
            e = np.geomspace(lo, hi, n + 1)
        else:
            e = np.linspace(lo, hi, n + 1)
        e[0], e[-1] = lo, hi
        edges[name] = e
    names = list(bounds)
    grids = np.meshgrid(*[np.arange(len(edges[n]) - 1) for n in names], indexing="ij")
    idx = {n: g.ravel() for n, g in zip(names, grids)}
    return Box({n: edges[n][idx[n]] for n in names}, {n: edges[n][idx[n] + 1] for n in names})


def bisect_range(
    fn_intervals,
    fn_points,
    box: Box,
    dims: Sequence[str],
    rel_tol: float = 1e-3,
    max_boxes: int = 20000,
    max_rounds: int = 40,
) -> tuple[float, float]:
    """Sound enclosure [lo, hi] of min and max of a scalar function over `box` by bisection.

    fn_intervals(box) -> (lo, hi) arrays: an interval extension over each sub-box.
    fn_points(point) -> values at the points (dict name -> array).
    Sub-boxes that cannot hold the minimum or the maximum (their interval is inside the values
    attained at sample points) are dropped; the rest are bisected along `dims` until the
    enclosure is within rel_tol of attained values or the budget is spent. The result is always
    sound: the hull of the intervals of all sub-boxes that were not proven irrelevant.
    """
    active = box
    attained_lo, attained_hi = math.inf, -math.inf
    kept_lo, kept_hi = math.inf, -math.inf  # hull of dropped boxes' intervals
    for _ in range(max_rounds):
        lo, hi = fn_intervals(active)
        mid = fn_points(active.midpoint())
        corner = fn_points({d: active.lo[d] for d in active.lo})
        finite = np.concatenate([np.ravel(mid), np.ravel(corner)])
        finite = finite[np.isfinite(finite)]
        if finite.size:
            attained_lo = min(attained_lo, float(finite.min()))
            attained_hi = max(attained_hi, float(finite.max()))
        scale = max(abs(attained_lo), abs(attained_hi), 1e-300)
        tol = rel_tol * scale
        needed = (lo < attained_lo - tol) | (hi > attained_hi + tol)
        if np.any(~needed):
            kept_lo = min(kept_lo, float(np.min(lo[~needed])))
            kept_hi = max(kept_hi, float(np.max(hi[~needed])))
        if not np.any(needed) or 2 * int(np.sum(needed)) > max_boxes or not dims:
            rest = active.take(np.flatnonzero(needed))
            if rest.size and np.any(needed):
                kept_lo = min(kept_lo, float(np.min(lo[needed])))
                kept_hi = max(kept_hi, float(np.max(hi[needed])))
            return kept_lo, kept_hi
        active = active.take(np.flatnonzero(needed)).bisect(dims)
    lo, hi = fn_intervals(active)
    return min(kept_lo, float(np.min(lo))), max(kept_hi, float(np.max(hi)))


def input_dependencies(ops: OpList) -> dict[tuple[int, int], set[tuple[int, int]]]:
    """(output index, element) -> set of (input index, element) it depends on."""
    deps: list[set] = [set() for _ in ops.ops]
    out: dict[tuple[int, int], set] = {}
    for k, op in enumerate(ops.ops):
        if op.kind == "input":
            deps[k] = {op.port}
        elif op.kind == "output":
            out[op.port] = set(deps[op.args[0]])
        else:
            for a in op.args:
                deps[k] |= deps[a]
    return out


def point_values(ops: OpList, point: Mapping[tuple[int, int], np.ndarray]) -> list[np.ndarray | None]:
    """float64 value of every op at K points (port -> array (K,)); None for outputs."""
    k_points = max([np.size(v) for v in point.values()] + [1])
    vals: list = [None] * len(ops.ops)
    with np.errstate(all="ignore"):
        for k, op in enumerate(ops.ops):
            if op.kind == "output":
                continue
            if op.kind == "input":
                vals[k] = np.broadcast_to(np.asarray(point[op.port], dtype=float), (k_points,))
            elif op.kind == "const":
                vals[k] = np.full(k_points, op.value)
            else:
                vals[k] = KIND_BY_NAME[op.kind].numpy(*[vals[a] for a in op.args])
    return vals
