"""A CasADi SX Function as a plain list of scalar operations: what every C back end walks.

`from_function(F)` reads F's SX algorithm (`n_instructions`, `instruction_id`, `instruction_input`,
`instruction_output`, `instruction_constant`) and returns an `OpList`: one `Op` per instruction, in
evaluation order, where each value-defining op is referred to by its position in the list (casadi's
work slots are reused, so they are resolved here once and never seen again). An op is

    Op(kind, args, value=None, port=None, name=None)

- ``kind``: "input", "output", "const" or an operation name from `KINDS` ("add", "cos", ...);
- ``args``: positions of the earlier ops whose values it reads;
- ``value``: the number of a "const";
- ``port``: (input index, element) of an "input", (output index, element) of an "output";
- ``name``: what the value is ("innovation", "u_unc"), where the controller named it.

Names: CasADi's SX graph has no names for intermediate values, so the controller marks the ones
it wants to see in the C (`Names`, `named_function`): each becomes one more output of the
Function, named "name:<quantity>" and appended after the real outputs, so casadi's evaluation
order of everything else is unchanged. `from_function` turns those outputs back into `Op.name`
and drops them; every pass below keeps a name on the op that carries its value (a merged or
rewritten op takes it over; a negation absorbed into a difference names it "minus_<name>").

Every op except "output" defines one value. Comparisons and logic ("lt", "not", ...) define a
truth value, as casadi does (1.0 or 0.0); `KINDS` says which kinds those are, so a back end can
type them. The same list feeds the float32 emitter (codegen.float_c), the fixed-point back end and
its range analysis, so everything here is a plain function of the list, independent of C:

- `evaluate`: run it in numpy (float64, or float32 rounding after every op), vectorised;
- `select_outputs`, `eliminate_dead`: keep some outputs and what they need;
- `simplify`: constant folding and CSE (value numbering, constants included);
- `reciprocal_divisions`, `merge_constant_factors`: fewer divisions and products;
- `absorb_negations`: -(a - b) as b - a, and the like (the fixed-point step's);
- `schedule`: an evaluation order with short live ranges;
- `inputs_reaching`: which inputs an output depends on.
- `named`: op position -> name.

An operation the emitters lack raises `UnsupportedOpError` naming the op, the Function and the
outputs that depend on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from kappa.codegen.errors import SpecError


class UnsupportedOpError(SpecError):
    """An SX operation the C back ends do not implement."""


@dataclass(frozen=True)
class OpKind:
    """What an operation is: its arity, whether it yields a truth value, and its float64 meaning."""

    name: str
    arity: int
    numpy: Callable[..., np.ndarray]
    logical: bool = False  # result is a truth value (1.0 / 0.0)


def _if_else_zero(c, x):
    return np.where(c != 0, x, 0.0)


def _sign(x):
    return np.sign(x)


_K = OpKind
#: The operations the back ends implement, keyed by casadi's OP_* code.
KINDS: dict[int, OpKind] = {
    ca.OP_ASSIGN: _K("assign", 1, lambda a: a),
    ca.OP_ADD: _K("add", 2, np.add),
    ca.OP_SUB: _K("sub", 2, np.subtract),
    ca.OP_MUL: _K("mul", 2, np.multiply),
    ca.OP_DIV: _K("div", 2, np.divide),
    ca.OP_NEG: _K("neg", 1, np.negative),
    ca.OP_TWICE: _K("twice", 1, lambda a: 2.0 * a),
    ca.OP_SQ: _K("sq", 1, np.square),
    ca.OP_INV: _K("inv", 1, lambda a: 1.0 / a),
    ca.OP_SQRT: _K("sqrt", 1, np.sqrt),
    ca.OP_EXP: _K("exp", 1, np.exp),
    ca.OP_LOG: _K("log", 1, np.log),
    ca.OP_POW: _K("pow", 2, np.power),
    ca.OP_CONSTPOW: _K("constpow", 2, np.power),
    ca.OP_SIN: _K("sin", 1, np.sin),
    ca.OP_COS: _K("cos", 1, np.cos),
    ca.OP_TAN: _K("tan", 1, np.tan),
    ca.OP_ASIN: _K("asin", 1, np.arcsin),
    ca.OP_ACOS: _K("acos", 1, np.arccos),
    ca.OP_ATAN: _K("atan", 1, np.arctan),
    ca.OP_ATAN2: _K("atan2", 2, np.arctan2),
    ca.OP_SINH: _K("sinh", 1, np.sinh),
    ca.OP_COSH: _K("cosh", 1, np.cosh),
    ca.OP_TANH: _K("tanh", 1, np.tanh),
    ca.OP_FABS: _K("fabs", 1, np.abs),
    ca.OP_SIGN: _K("sign", 1, _sign),
    ca.OP_FMIN: _K("fmin", 2, np.fmin),
    ca.OP_FMAX: _K("fmax", 2, np.fmax),
    ca.OP_FLOOR: _K("floor", 1, np.floor),
    ca.OP_CEIL: _K("ceil", 1, np.ceil),
    ca.OP_LT: _K("lt", 2, lambda a, b: (a < b).astype(float), logical=True),
    ca.OP_LE: _K("le", 2, lambda a, b: (a <= b).astype(float), logical=True),
    ca.OP_EQ: _K("eq", 2, lambda a, b: (a == b).astype(float), logical=True),
    ca.OP_NE: _K("ne", 2, lambda a, b: (a != b).astype(float), logical=True),
    ca.OP_NOT: _K("not", 1, lambda a: (a == 0).astype(float), logical=True),
    ca.OP_AND: _K("and", 2, lambda a, b: ((a != 0) & (b != 0)).astype(float), logical=True),
    ca.OP_OR: _K("or", 2, lambda a, b: ((a != 0) | (b != 0)).astype(float), logical=True),
    ca.OP_IF_ELSE_ZERO: _K("if_else_zero", 2, _if_else_zero),
}
KIND_BY_NAME: dict[str, OpKind] = {k.name: k for k in KINDS.values()}

#: the ops that can turn a NaN or an infinity into a finite value
CLAMPS = ("fmin", "fmax")

_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


@dataclass(frozen=True)
class Op:
    """One scalar operation; see the module docstring."""

    kind: str
    args: tuple[int, ...] = ()
    value: float | None = None
    port: tuple[int, int] | None = None
    name: str | None = None

    @property
    def defines_value(self) -> bool:
        return self.kind != "output"

    @property
    def logical(self) -> bool:
        info = KIND_BY_NAME.get(self.kind)
        return bool(info and info.logical)


@dataclass(frozen=True)
class Port:
    """A named input or output of the Function: `size` scalars, element e at (index, e)."""

    name: str
    size: int


#: output-name prefix of the outputs `named_function` adds for named quantities
NAME_PREFIX = "name:"


class Names:
    """Named quantities of an SX graph, collected while it is built:

        names = Names()
        e = names("innovation", y - xh[0])      # returns the value itself

    Only non-constant scalar SX values are kept (a constant or a float has nothing to name);
    a quantity marked twice keeps its first value. Where one value gets several names the first
    marked wins, unless a later one is marked with first=True (it then goes before the others).
    A negation's operand is named too, minus_<name> (casadi writes c * (-x) as -(c * x)).
    """

    def __init__(self) -> None:
        self._items: list[tuple[str, ca.SX]] = []

    def __call__(self, name: str, value, first: bool = False):
        if not name.isidentifier():
            raise ValueError(f"quantity name {name!r} is not an identifier")
        if isinstance(value, ca.SX) and value.is_scalar() and not value.is_constant() \
                and name not in {n for n, _ in self._items}:
            if first:
                self._items.insert(0, (name, value))
            else:
                self._items.append((name, value))
            if value.is_op(ca.OP_NEG):
                self(_minus(name), value.dep(0))
        return value

    def items(self) -> list[tuple[str, ca.SX]]:
        return list(self._items)

    def __len__(self) -> int:
        return len(self._items)


def named_function(name: str, inputs: Sequence[ca.SX], outputs: Sequence[ca.SX], input_names: Sequence[str],
                   output_names: Sequence[str], names: Names | None) -> ca.Function:
    """ca.Function(name, inputs, outputs, ...) with one more output per named quantity (see the
    module docstring): `from_function` reads them as names, the real outputs are unchanged."""
    marks = names.items() if names is not None else []
    return ca.Function(name, list(inputs), list(outputs) + [v for _, v in marks], list(input_names),
                       list(output_names) + [NAME_PREFIX + n for n, _ in marks], {"live_variables": False})


def without_names(fn: ca.Function) -> ca.Function:
    """`fn` without the outputs `named_function` added (for casadi's own code generator)."""
    keep = [i for i in range(fn.n_out()) if not fn.name_out(i).startswith(NAME_PREFIX)]
    if len(keep) == fn.n_out():
        return fn
    syms = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    outs = fn.call(syms)
    return ca.Function(fn.name(), syms, [outs[i] for i in keep], fn.name_in(), [fn.name_out(i) for i in keep],
                       {"live_variables": False})


def _minus(name: str) -> str:
    """The name of -x for x named `name`: minus_x, or x for minus_x."""
    return name[len("minus_"):] if name.startswith("minus_") else f"minus_{name}"


@dataclass(frozen=True)
class OpList:
    """An SX Function as ops in evaluation order, with its named inputs and outputs."""

    name: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    ops: tuple[Op, ...]
    #: output elements that are structural zeros (casadi emits no op for them)
    zeros: frozenset[tuple[int, int]] = field(default_factory=frozenset)

    # ----------------------------------------------------------------- lookup
    def input_index(self, name: str) -> int:
        return [p.name for p in self.inputs].index(name)

    def output_index(self, name: str) -> int:
        names = [p.name for p in self.outputs]
        if name not in names:
            raise KeyError(f"{self.name} has no output {name!r}; outputs: {', '.join(names)}")
        return names.index(name)

    def kinds_used(self) -> list[str]:
        """Sorted names of the operations (not inputs/outputs/constants) the list contains."""
        return sorted({op.kind for op in self.ops} - {"input", "output", "const"})

    def _cone(self, output: str | None = None, through_clamps: bool = True, seed: int | None = None) -> list[bool]:
        """need[k]: op k is in the cone of `output` (or of op `seed`), not past a min/max when
        through_clamps is False."""
        o = self.output_index(output) if output is not None else None
        need = [False] * len(self.ops)
        if seed is not None:
            need[seed] = True
        for k in range(len(self.ops) - 1, -1, -1):
            op = self.ops[k]
            if o is not None and op.kind == "output" and op.port[0] == o:
                need[k] = True
            if need[k] and (through_clamps or op.kind not in CLAMPS):
                for a in op.args:
                    need[a] = True
        return need

    def inputs_reaching(self, output: str, through_clamps: bool = True) -> set[tuple[int, int]]:
        """(input index, element) of every input some element of `output` depends on; with
        through_clamps False only along paths without fmin/fmax, which can turn a NaN or an
        infinity into a finite bound, so only those paths carry a non-finite input through."""
        need = self._cone(output, through_clamps)
        return {op.port for k, op in enumerate(self.ops) if need[k] and op.kind == "input"}

    def clamped_operands(self, output: str) -> list[int]:
        """The ops entering an fmin/fmax in `output`'s cone that depend on an input no unclamped
        path carries to `output`: where a step must check finiteness itself (a clamped ESO
        innovation hides an infinite estimate from the torque)."""
        need = self._cone(output)
        unclamped = self.inputs_reaching(output, through_clamps=False)
        found = []
        for k, op in enumerate(self.ops):
            if not (need[k] and op.kind in CLAMPS):
                continue
            for a in op.args:
                if self.ops[a].kind == "const" or self.ops[a].kind in CLAMPS or a in found:
                    continue  # a clamp's own operands are looked at as such
                if self._inputs_of(a) - unclamped:
                    found.append(a)
        return found

    def _inputs_of(self, k: int) -> set[tuple[int, int]]:
        need = self._cone(seed=k)
        return {op.port for j, op in enumerate(self.ops) if need[j] and op.kind == "input"}

    def count(self, kind: str) -> int:
        return sum(op.kind == kind for op in self.ops)

    def named(self) -> dict[int, str]:
        """op position -> name, for the ops the controller named."""
        return {k: op.name for k, op in enumerate(self.ops) if op.name}

    # ----------------------------------------------------------------- passes
    def select_outputs(self, names: Sequence[str]) -> "OpList":
        """The same computation with only the outputs `names` (in that order), dead ops removed."""
        keep = [self.output_index(n) for n in names]
        renumber = {old: new for new, old in enumerate(keep)}
        ops = [
            replace(op, port=(renumber[op.port[0]], op.port[1]))
            if op.kind == "output" and op.port[0] in renumber else op
            for op in self.ops
        ]
        live = [not (op.kind == "output" and self.ops[k].port[0] not in renumber) for k, op in enumerate(ops)]
        zeros = frozenset((renumber[o], e) for o, e in self.zeros if o in renumber)
        pruned = replace(self, outputs=tuple(self.outputs[i] for i in keep), ops=tuple(ops), zeros=zeros)
        return pruned._keep(live).eliminate_dead()

    def eliminate_dead(self) -> "OpList":
        """Drop ops no output depends on."""
        live = [False] * len(self.ops)
        for k in range(len(self.ops) - 1, -1, -1):
            op = self.ops[k]
            if op.kind == "output":
                live[k] = True
            if live[k]:
                for a in op.args:
                    live[a] = True
        return self._keep(live)

    def simplify(self) -> "OpList":
        """Fold constant ops, merge identical ops (CSE, constants included), drop dead ones.

        Folding is done in float64 and the result rounded once by the back end, so a folded
        chain is never less accurate than the ops it replaces.
        """
        ops: list[Op] = []
        remap: dict[int, int] = {}
        seen: dict[tuple, int] = {}
        for k, op in enumerate(self.ops):
            op = replace(op, args=tuple(remap[a] for a in op.args))
            if op.kind == "assign":  # a copy: alias the argument
                remap[k] = op.args[0]
                _give_name(ops, remap[k], op.name)
                continue
            if op.kind not in ("input", "output", "const") and all(ops[a].kind == "const" for a in op.args):
                fn = KIND_BY_NAME[op.kind].numpy
                with np.errstate(all="ignore"):
                    folded = float(fn(*[np.float64(ops[a].value) for a in op.args]))
                if math.isfinite(folded):
                    op = Op("const", value=folded, name=op.name)
            if op.kind == "output":
                ops.append(op)
                continue
            key = (op.kind, op.args, _const_key(op.value), op.port)
            if key in seen:
                remap[k] = seen[key]
                _give_name(ops, remap[k], op.name)
                continue
            seen[key] = remap[k] = len(ops)
            ops.append(op)
        return replace(self, ops=tuple(ops)).eliminate_dead()

    def absorb_negations(self) -> "OpList":
        """-x computed without a negation where x is built of subtractions, sums, negations,
        constants and products: -(a - b) = b - a, -((u + v) - y) = -u + (y - v) (when -u needs
        no negation), -(a + b) = -a + -b, -(-a) = a, -(c a) = (-c) a.

        For the fixed-point design, where a negation costs a value's worth of instructions:
        the lever arm's u_unc = -S and u = clamp(-(kappa_w S)) become sums and differences the
        two share (32 AVR cycles less). The rewrite is exact in real arithmetic, which is what
        the fixed-point bound is proven against; in float it may round differently (only the
        reassociation), so the float32 emitter does not use it.
        """
        ops: list[Op] = []
        remap: dict[int, int] = {}

        def add(op: Op) -> int:
            ops.append(op)
            return len(ops) - 1

        def negated(k: int, depth: int = 0) -> int | None:
            """A new op (or an old one) yielding -value(k) without a negation, else None; it
            is named after k's name where it has none (`_minus`)."""
            result = negation(k, depth)
            if result is not None and ops[k].name:
                _give_name(ops, result, _minus(ops[k].name))
            return result

        def negation(k: int, depth: int) -> int | None:
            op = ops[k]
            if op.kind == "sub":
                x, y = op.args
                if ops[x].kind == "add" and depth < 4:   # -((u + v) - y) = -u + (y - v)
                    for u, v in (ops[x].args, ops[x].args[::-1]):
                        minus_u = negated(u, depth + 1)
                        if minus_u is not None:
                            return add(Op("add", (minus_u, add(Op("sub", (y, v))))))
                return add(Op("sub", (y, x)))
            if op.kind == "add" and depth < 4:   # -(a + b) = -a + -b
                minus = [negated(a, depth + 1) for a in op.args]
                if None not in minus:
                    return add(Op("add", tuple(minus)))
            if op.kind == "neg":
                return op.args[0]
            if op.kind == "const" and op.value is not None:
                return add(Op("const", value=-op.value))
            if op.kind == "mul" and depth < 4:
                for j in (1, 0):
                    inner = negated(op.args[j], depth + 1)
                    if inner is not None:
                        args = list(op.args)
                        args[j] = inner
                        return add(Op("mul", tuple(args)))
            return None

        for k, op in enumerate(self.ops):
            op = replace(op, args=tuple(remap[a] for a in op.args))
            if op.kind == "neg":
                fresh = len(ops)
                direct = negated(op.args[0])
                if direct is not None:
                    remap[k] = direct
                    if op.name and (direct >= fresh or not ops[direct].name):  # the negation's own name first
                        ops[direct] = replace(ops[direct], name=op.name)
                    continue
            remap[k] = add(op)
        return replace(self, ops=tuple(ops)).simplify()

    def reciprocal_divisions(self) -> "OpList":
        """x / c with a constant c becomes x * (1/c): one soft-float division fewer per use.

        1/c is computed in float64 and rounded once, so the product is within 1.5 units in the
        last place of the quotient (exact when c is a power of two).
        """
        ops = list(self.ops)
        extra: list[Op] = []
        for k, op in enumerate(self.ops):
            if op.kind == "div" and self.ops[op.args[1]].kind == "const":
                c = self.ops[op.args[1]].value
                if c != 0.0 and math.isfinite(1.0 / c):
                    extra.append(Op("const", value=1.0 / c))
                    ops[k] = replace(op, kind="mul", args=(op.args[0], len(self.ops) + len(extra) - 1))
        if not extra:
            return self
        # constants go first: renumber everything after them
        shift = len(extra)
        moved = [replace(op, args=tuple(a + shift if a < len(self.ops) else a - len(self.ops) for a in op.args))
                 for op in ops]
        return replace(self, ops=tuple(extra) + tuple(moved)).simplify()

    def merge_constant_factors(self) -> "OpList":
        """(c1 * x) * c2 becomes (c1 c2) * x when c1 * x has no other use: one product fewer.

        c1 c2 is formed in float64 and rounded once; the result moves by at most about one unit
        in the last place. Together with `reciprocal_divisions` this turns f_nom = -G cos / I
        into one product.
        """
        uses = [0] * len(self.ops)
        for op in self.ops:
            for a in op.args:
                uses[a] += 1
        ops = list(self.ops)
        extra: list[Op] = []
        n = len(self.ops)

        def node(a: int) -> Op:
            return extra[a - n] if a >= n else ops[a]

        def const_and_other(op: Op):
            if op.kind == "mul":
                for i in (0, 1):
                    if node(op.args[i]).kind == "const":
                        return node(op.args[i]).value, op.args[1 - i]
            return None

        for k, op in enumerate(self.ops):
            outer = const_and_other(op)
            if outer is None:
                continue
            c2, inner_index = outer
            if inner_index >= n or uses[inner_index] != 1:
                continue
            inner = const_and_other(node(inner_index))
            if inner is None:
                continue
            c1, x = inner
            product = c1 * c2
            if not math.isfinite(product) or product == 0.0:
                continue
            extra.append(Op("const", value=product))
            ops[k] = replace(op, kind="mul", args=(n + len(extra) - 1, x))
        if not extra:
            return self
        shift = len(extra)
        moved = [replace(op, args=tuple(a + shift if a < n else a - n for a in op.args)) for op in ops]
        return replace(self, ops=tuple(extra) + tuple(moved)).simplify()

    def schedule(self) -> "OpList":
        """Reorder for short live ranges: outputs one by one, each op right before its first use.

        Each output's expression tree is evaluated depth first (the deeper operand first, as
        Sethi-Ullman numbering suggests), and every output is assigned as soon as its value
        exists, so few values are alive at once: on an 8-bit MCU each live float is four
        registers, and values that do not fit are spilled to the stack around every soft-float
        call. The computation is unchanged (same ops, same operands).
        """
        depth = [0] * len(self.ops)
        for k, op in enumerate(self.ops):
            depth[k] = 1 + max((depth[a] for a in op.args), default=0) if op.kind not in ("input", "const") else 0
        users: dict[int, list[int]] = {}
        for k, op in enumerate(self.ops):
            if op.kind == "output":
                users.setdefault(op.args[0], []).append(k)
        order: list[int] = []
        placed = [False] * len(self.ops)

        def place(k: int) -> None:
            stack = [(k, False)]
            while stack:
                node, expanded = stack.pop()
                if placed[node]:
                    continue
                if expanded:
                    placed[node] = True
                    order.append(node)
                    for out in users.get(node, ()):
                        if not placed[out]:
                            placed[out] = True
                            order.append(out)
                    continue
                stack.append((node, True))
                args = sorted(set(self.ops[node].args), key=lambda a: depth[a])  # deepest popped first
                stack.extend((a, False) for a in args if not placed[a])

        # outputs in the order their values are first computed (the Function's own order)
        outputs = sorted((k for k, op in enumerate(self.ops) if op.kind == "output"),
                         key=lambda k: (self.ops[k].args[0], self.ops[k].port))
        for k in outputs:
            place(self.ops[k].args[0])
            if not placed[k]:
                placed[k] = True
                order.append(k)
        position = {old: new for new, old in enumerate(order)}
        ops = tuple(replace(self.ops[old], args=tuple(position[a] for a in self.ops[old].args)) for old in order)
        return replace(self, ops=ops)

    def _keep(self, live: list[bool]) -> "OpList":
        remap: dict[int, int] = {}
        ops: list[Op] = []
        for k, op in enumerate(self.ops):
            if not live[k]:
                continue
            remap[k] = len(ops)
            ops.append(replace(op, args=tuple(remap[a] for a in op.args)))
        return replace(self, ops=tuple(ops))

    # ----------------------------------------------------------------- evaluation
    def evaluate(self, *inputs, dtype=np.float64) -> list[np.ndarray]:
        """Run the ops in numpy. Each input is an array of shape (size,) or (size, N) for N cases.

        With dtype=np.float32 every op result is rounded to float32, as C float arithmetic does
        (transcendentals come from numpy, not from the C library). Returns one array per output.
        """
        if len(inputs) != len(self.inputs):
            raise ValueError(f"{self.name} takes {len(self.inputs)} inputs, got {len(inputs)}")
        arrays = [np.asarray(x, dtype=np.float64) for x in inputs]
        shape = np.broadcast_shapes(*[a.shape[1:] for a in arrays]) if arrays else ()
        values: list[np.ndarray | None] = [None] * len(self.ops)
        outs = [np.zeros((p.size,) + shape, dtype=dtype) for p in self.outputs]
        with np.errstate(all="ignore"):
            for k, op in enumerate(self.ops):
                if op.kind == "input":
                    i, e = op.port
                    v = arrays[i][e]
                elif op.kind == "const":
                    v = np.float64(op.value)
                elif op.kind == "output":
                    o, e = op.port
                    outs[o][e] = values[op.args[0]]
                    continue
                else:
                    v = KIND_BY_NAME[op.kind].numpy(*[values[a] for a in op.args])
                values[k] = np.asarray(v, dtype=dtype)
        return outs

    def __str__(self) -> str:
        lines = [f"{self.name}({', '.join(f'{p.name}[{p.size}]' for p in self.inputs)})"
                 f" -> ({', '.join(f'{p.name}[{p.size}]' for p in self.outputs)})"]
        for k, op in enumerate(self.ops):
            extra = f" {op.value!r}" if op.kind == "const" else f" {op.port}" if op.port else ""
            named = f"  ({op.name})" if op.name else ""
            lines.append(f"  {k:4d} {op.kind:<12}{list(op.args) if op.args else ''}{extra}{named}")
        return "\n".join(lines)


def _give_name(ops: list[Op], k: int, name: str | None) -> None:
    """ops[k] takes `name` if it has none (a value keeps the first name it was given)."""
    if name and not ops[k].name:
        ops[k] = replace(ops[k], name=name)


def _const_key(value: float | None):
    if value is None:
        return None
    return float(value).hex()  # distinguishes -0.0 from 0.0


# --------------------------------------------------------------------------- reading casadi
def from_function(fn: ca.Function, context: str = "") -> OpList:
    """Walk the SX algorithm of `fn` into an OpList.

    `context` (e.g. "spec 'lever_arm'") prefixes error messages. Raises UnsupportedOpError for an
    operation not in `KINDS`, naming it and the outputs that depend on it.
    """
    if not fn.is_a("SXFunction"):
        raise SpecError(f"{context or fn.name()}: {fn.name()} is not an SX Function; expand it first")
    for i in range(fn.n_in()):
        if not fn.sparsity_in(i).is_dense():
            raise SpecError(f"{context or fn.name()}: input {fn.name_in(i)} of {fn.name()} is not dense")
    marks = {o: fn.name_out(o)[len(NAME_PREFIX):] for o in range(fn.n_out()) if fn.name_out(o).startswith(NAME_PREFIX)}
    real = [o for o in range(fn.n_out()) if o not in marks]
    if real != list(range(len(real))):
        raise SpecError(f"{context or fn.name()}: {fn.name()}'s named quantities must come after its outputs")
    for o in range(fn.n_out()):
        if fn.size2_out(o) != 1:
            raise SpecError(f"{context or fn.name()}: output {fn.name_out(o)} of {fn.name()} is not a column")
    slot_value: dict[int, int] = {}  # casadi work slot -> position of the op that last wrote it
    ops: list[Op] = []
    written: set[tuple[int, int]] = set()
    unsupported: list[tuple[int, int]] = []  # (instruction, op code)
    rows = [fn.sparsity_out(o).row() for o in range(fn.n_out())]
    for k in range(fn.n_instructions()):
        code = fn.instruction_id(k)
        ins = list(fn.instruction_input(k))
        outs = list(fn.instruction_output(k))
        if code == ca.OP_INPUT:
            op = Op("input", port=(int(ins[0]), int(ins[1])))
        elif code == ca.OP_OUTPUT:
            o, nz = int(outs[0]), int(outs[1])
            if o in marks:  # a named quantity: the name goes onto the op that computes it
                _give_name(ops, slot_value[ins[0]], marks[o])
                continue
            element = int(rows[o][nz])  # outputs are columns: the element is the row
            ops.append(Op("output", args=(slot_value[ins[0]],), port=(o, element)))
            written.add((o, element))
            continue
        elif code == ca.OP_CONST:
            op = Op("const", value=float(fn.instruction_constant(k)))
        elif code in KINDS:
            kind = KINDS[code]
            op = Op(kind.name, args=tuple(slot_value[s] for s in ins[: kind.arity]))
        else:
            unsupported.append((k, code))
            op = Op("unsupported", args=tuple(slot_value[s] for s in ins if s in slot_value), value=code)
        slot_value[outs[0]] = len(ops)
        ops.append(op)
    inputs = tuple(Port(fn.name_in(i), fn.numel_in(i)) for i in range(fn.n_in()))
    outputs = tuple(Port(fn.name_out(o), fn.numel_out(o)) for o in real)
    zeros = frozenset((o, e) for o in real for e in range(outputs[o].size)) - written
    result = OpList(fn.name(), inputs, outputs, tuple(ops), frozenset(zeros))
    if unsupported:
        _raise_unsupported(result, unsupported, fn, context)
    return result


def _raise_unsupported(oplist: OpList, unsupported, fn: ca.Function, context: str) -> None:
    k, code = unsupported[0]
    position = next(i for i, op in enumerate(oplist.ops) if op.kind == "unsupported")
    # which outputs depend on the offending op
    depends = [False] * len(oplist.ops)
    depends[position] = True
    affected = []
    for i, op in enumerate(oplist.ops):
        if any(depends[a] for a in op.args):
            depends[i] = True
            if op.kind == "output":
                affected.append(oplist.outputs[op.port[0]].name)
    name = _OP_NAMES.get(code, f"op {code}")
    others = sorted({_OP_NAMES.get(c, str(c)) for _, c in unsupported[1:]} - {name})
    prefix = f"{context}: " if context else ""
    also = f" (also unsupported: {', '.join(others)})" if others else ""
    supported = ", ".join(sorted(k.name for k in KINDS.values()))
    raise UnsupportedOpError(
        f"{prefix}operation {name[3:].lower()} ({name}) at instruction {k} of {fn.name()}"
        f" (feeds {', '.join(dict.fromkeys(affected)) or 'no output'}) is not supported by the C"
        f" emitter{also}; supported: {supported}"
    )


def expression_ops(expr: ca.SX, symbols: Sequence[ca.SX], name: str, context: str = "") -> OpList:
    """OpList of a scalar or column SX expression in `symbols` (a convenience for checks)."""
    fn = ca.Function(name, list(symbols), [expr], {"live_variables": False})
    return from_function(fn, context)
