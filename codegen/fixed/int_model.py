"""Bit-exact numpy model of the generated fixed-point step (`FixedProgram` semantics).

`run(program, inputs)` evaluates every node on N cases at once in int64 and returns the integer
outputs; `check_containers=True` also verifies that every value, every working value and every
aligned operand fits the C container the emitter gives it, and raises `OverflowFound` naming the
node otherwise (the range analysis proves this cannot happen inside the declared box; the model
confirms it at the points it is run on).

The C code and this model implement the same integer operations (see codegen.fixed.program),
so for equal integer inputs their outputs are equal bit for bit; tests/test_fixed_c.py checks it
on 10^5 random cases.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from kappa.codegen.fixed.program import FixedProgram, FNode, operand_bits


class OverflowFound(AssertionError):
    """A value left its C container (a bug in the range proof or an input outside the box)."""


def sh(x: np.ndarray, s: int, rounding: str = "floor") -> np.ndarray:
    """x * 2^s (s >= 0) or floor / nearest of x / 2^-s (s < 0), in int64."""
    if s >= 0:
        return x << s
    if rounding == "nearest":
        return (x + (1 << (-s - 1))) >> (-s)
    return x >> (-s)


def _limits(w: int) -> tuple[int, int]:
    return -(1 << (w - 1)), (1 << (w - 1)) - 1


def mul_prim(prim: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if prim == "m16":
        return a * b
    if prim == "m32x16":
        return (a >> 16) * b + (((a & 0xFFFF) * b) >> 16)
    if prim == "m32x32":
        ah, al, bh, bl = a >> 16, a & 0xFFFF, b >> 16, b & 0xFFFF
        return ah * bh + ((ah * bl) >> 16) + ((al * bh) >> 16)
    raise ValueError(prim)


def _trunc_div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    q = np.abs(a) // np.maximum(np.abs(b), 1)
    return np.where((a < 0) != (b < 0), -q, q)


class _Checker:
    def __init__(self, program: FixedProgram, enabled: bool) -> None:
        self.program = program
        self.enabled = enabled

    def fits(self, i: int, what: str, x: np.ndarray, w: int, symmetric: bool = False) -> None:
        if not self.enabled:
            return
        lo, hi = _limits(w)
        if symmetric:
            lo = -hi
        if x.size and (x.min() < lo or x.max() > hi):
            n = self.program.nodes[i]
            bad = np.flatnonzero((x < lo) | (x > hi))
            raise OverflowFound(
                f"node {i} ({n.kind}{' ' + n.prim if n.prim else ''}, op {n.op}): {what} leaves int{w}"
                f" at {bad.size} case(s), e.g. case {bad[0]} value {int(x[bad[0]])}"
            )


def table_lookup(node: FNode, a: np.ndarray) -> np.ndarray:
    t = node.table
    values = np.asarray(t.values, dtype=np.int64)
    if t.kind == "periodic":
        p = sh(mul_prim(t.prim, a, np.int64(t.mult)), t.shift)
        phase = (p + t.offset) & 0xFFFF
    else:
        if t.shift >= 0:
            limit = 1 << max(15 - t.shift, 0)
            p = np.clip(a, -limit, limit) << t.shift
        else:
            p = a >> (-t.shift)
        phase = np.clip(p, -(1 << 15), (1 << 15) - 1) + t.offset
    idx, frac = phase >> 8, phase & 0xFF
    y0, y1 = values[idx], values[idx + 1]
    return y0 + (((y1 - y0) * frac) >> 8)


def saturate(node: FNode, a: np.ndarray) -> np.ndarray:
    if node.post > 0:  # clamp first (in the source's units) so the left shift cannot overflow
        a = np.clip(a, node.lo_q >> node.post, -((-node.hi_q) >> node.post))
    return np.clip(sh(a, node.post, node.rounding), node.lo_q, node.hi_q)


def run(
    program: FixedProgram,
    inputs: Mapping[tuple[int, int], np.ndarray],
    check_containers: bool = True,
) -> tuple[dict[tuple[int, int], np.ndarray], list[np.ndarray]]:
    """Evaluate `program` on N cases.

    inputs : (input index, element) -> int array (N,) for every element in
        `program.input_formats` (state, signals and derived constants, as integers).
    Returns (outputs: (output index, element) -> int64 array (N,), values of every node).
    """
    chk = _Checker(program, check_containers)
    n_cases = max([np.size(v) for v in inputs.values()] + [1])
    vals: list[np.ndarray] = []
    for i, n in enumerate(program.nodes):
        kind = n.kind
        if kind in ("state", "in"):
            v = np.broadcast_to(np.asarray(inputs[n.port], dtype=np.int64), (n_cases,)).copy()
            chk.fits(i, "input", v, n.fmt.w, symmetric=True)
            vals.append(v)
            continue
        if kind == "const":
            vals.append(np.full(n_cases, n.q, dtype=np.int64))
            continue
        a = vals[n.args[0]]
        b = vals[n.args[1]] if len(n.args) > 1 else None
        if kind in ("add", "sub", "fmin", "fmax"):
            x, y = sh(a, n.align[0]), sh(b, n.align[1])
            chk.fits(i, "aligned operand", x, n.work)
            chk.fits(i, "aligned operand", y, n.work)
            work = {"add": lambda: x + y, "sub": lambda: x - y,
                    "fmin": lambda: np.minimum(x, y), "fmax": lambda: np.maximum(x, y)}[kind]()
        elif kind == "mul":
            x, y = sh(a, n.align[0]), sh(b, n.align[1])
            for j, v in enumerate((x, y)):
                chk.fits(i, f"product operand {j}", v, operand_bits(program, n, j))
            work = mul_prim(n.prim, x, y)
            if n.unit is not None:
                j, one = n.unit
                other = (a, b)[1 - j]
                bypass = sh(other, n.fmt.f - program.nodes[n.args[1 - j]].fmt.f, n.rounding)
                result = sh(work, n.post, n.rounding)
                v = np.where((a, b)[j] == one, bypass, result)
                chk.fits(i, "result", v, n.fmt.w, symmetric=True)
                vals.append(v)
                continue
        elif kind == "scale":
            work = a if n.sign > 0 else -a
        elif kind == "neg":
            work = -a
        elif kind == "fabs":
            work = np.abs(a)
        elif kind == "div":
            x = sh(a, n.align[0])
            chk.fits(i, "shifted numerator", x, 32)
            work = _trunc_div(x, b)
        elif kind in ("sin", "cos", "tanh"):
            work = table_lookup(n, a)
        elif kind == "sat":
            v = saturate(n, a)
            chk.fits(i, "saturated state", v, n.fmt.w, symmetric=True)
            vals.append(v)
            continue
        else:  # pragma: no cover - lower() emits only the kinds above
            raise NotImplementedError(kind)
        chk.fits(i, "working value", work, n.work)
        if n.post < 0 and n.rounding == "nearest":
            chk.fits(i, "rounding offset", work + (1 << (-n.post - 1)), n.work)
        v = sh(work, n.post, n.rounding)
        chk.fits(i, "result", v, n.fmt.w, symmetric=True)
        vals.append(v)
    outputs = {port: vals[i] for port, i in program.outputs.items()}
    return outputs, vals
