"""The float32 C back end: an `OpList` (codegen.sx_ops) becomes C99 statements.

`emit(ops, inputs, outputs)` returns one C declaration per computed value,

    const float velocity_error = kappa_sub(x2_estimate, in->rd);
    const float t21 = d->law_k_v * velocity_error;

in evaluation order, then the output assignments. A value the controller named (`Op.name`:
innovation, eta_over_b, u_unc, ...) is declared under its name; the others are numbered by their
position in the prepared op list. Inputs and constants are not given locals:
an input is read where used through the C expression the caller maps it to (`in->y`,
`d->law_k_e`), and a constant is written as the shortest f-suffixed literal that rounds to the same
float32 (`42.918455f`). `sx_ops.OpList.simplify` runs first, so identical constants and identical
sub-expressions (casadi repeats `fabs(u_unc)` in eq. 22, for instance) are computed once and chains
of constants are folded in float64. Truth values (comparisons, logic) are `bool`. fmin/fmax call
the inline helpers `kappa_fminf`/`kappa_fmaxf` of kappa_controller.c.j2, which compare the IEEE
754 bit patterns as integers: exact for every non-NaN value, a few cycles instead of a soft-float
compare, and a NaN never comes out of a clamp between two numbers (it lands on a bound). (A
dedicated symmetric clamp, |x| against c as unsigned integers, measured 33 cycles slower in the
lever arm's step on the AVR than this pair.) A product
with an input listed in `unit_inputs` (a derived constant that is exactly 1 at the spec defaults,
such as kappa_w of eq. 11 when w = 0) is bypassed at run time when that input is exactly 1,
which is exact (x * 1 = x). In the step, additions and subtractions call `kappa_add` /
`kappa_sub` (`exact_sums`): on the AVR a same-sign, same-exponent difference (the cancellation
a tracking loop has in y - xh1, y - r, d + u) is exact by Sterbenz's lemma and is normalised
a byte and a nibble at a time instead of avr-libc's bit at a time; bit-identical results, and
on the host plain `a + b`, `a - b`. exp, sin, cos, tanh, log, atan, sinh, cosh, asin and acos
call generated functions (`kappa_expf`..., codegen.float_functions), the same bits on the host
and the AVR, where libm's differ between them; they are reported in `Emitted.helpers`. Only the
libm functions the op list uses are reported in `Emitted.libm` (sqrt, tan, atan2, pow, floor,
ceil, fabs, and sqrtf for asin and acos), so a header includes <math.h> only when the spec needs
it.

`rounding_error_bound` is the matching error model: a running (forward) bound on how far the
float32 evaluation of the same op list can be from the exact value, used by the tests to state and
assert the equivalence tolerance of generated C against the CasADi Function in float64.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from kappa.codegen import float_functions
from kappa.codegen.c_format import c_float, c_float_toward_zero, c_identifier, unique_names  # noqa: F401
from kappa.codegen.sx_ops import KIND_BY_NAME, OpList

#: float32 unit roundoff: one correctly rounded op is within UNIT * |result| of the exact value.
UNIT = 2.0**-24
#: allowance for a libm function (sinf, expf, ...), in units of UNIT times max(|result|, scale).
LIBM_ULPS = 4.0

#: kind -> (C format with {0}, {1} for the arguments, libm function or None)
_FORMATS: dict[str, tuple[str, str | None]] = {
    "add": ("{0} + {1}", None),
    "sub": ("{0} - {1}", None),
    "mul": ("{0} * {1}", None),
    "div": ("{0} / {1}", None),
    "neg": ("-{0}", None),
    "twice": ("2.0f * {0}", None),
    "sq": ("{0} * {0}", None),
    "inv": ("1.0f / {0}", None),
    "sqrt": ("sqrtf({0})", "sqrtf"),
    "exp": ("kappa_expf({0})", None),  # codegen.float_functions: the same bits on host and AVR
    "log": ("kappa_logf({0})", None),
    "pow": ("powf({0}, {1})", "powf"),
    "sin": ("kappa_sinf({0})", None),
    "cos": ("kappa_cosf({0})", None),
    "tan": ("tanf({0})", "tanf"),
    "asin": ("kappa_asinf({0})", None),
    "acos": ("kappa_acosf({0})", None),
    "atan": ("kappa_atanf({0})", None),
    "atan2": ("atan2f({0}, {1})", "atan2f"),
    "sinh": ("kappa_sinhf({0})", None),
    "cosh": ("kappa_coshf({0})", None),
    "tanh": ("kappa_tanhf({0})", None),
    "fabs": ("fabsf({0})", "fabsf"),
    "floor": ("floorf({0})", "floorf"),
    "ceil": ("ceilf({0})", "ceilf"),
    "sign": ("(({0} > 0.0f) ? 1.0f : (({0} < 0.0f) ? -1.0f : 0.0f))", None),
    "fmin": ("kappa_fminf({0}, {1})", None),
    "fmax": ("kappa_fmaxf({0}, {1})", None),
    "lt": ("{0} < {1}", None),
    "le": ("{0} <= {1}", None),
    "eq": ("{0} == {1}", None),
    "ne": ("{0} != {1}", None),
    "not": ("!{0}", None),
    "and": ("{0} && {1}", None),
    "or": ("{0} || {1}", None),
    "if_else_zero": ("{0} ? {1} : 0.0f", None),
}
#: add and sub in a step emitted with exact_sums
_EXACT_SUMS = {"add": "kappa_add({0}, {1})", "sub": "kappa_sub({0}, {1})"}
#: kinds whose arguments are truth values (all arguments, or just the first for if_else_zero)
_BOOL_ARGS = {"not": (0,), "and": (0, 1), "or": (0, 1), "if_else_zero": (0,)}


@dataclass(frozen=True)
class Emitted:
    """C statements (no indentation) and the libm functions they call."""

    lines: tuple[str, ...]
    libm: frozenset[str]
    finite_flags: tuple[str, ...] = ()  # C expressions, true while the values clamp_guard names are finite
    exact_sums: bool = False  # calls kappa_add / kappa_sub (template exact_sums.c.j2)
    helpers: frozenset[str] = frozenset()  # generated functions it calls (kappa_functions.c.j2)


def emit(
    ops: OpList,
    inputs: Mapping[tuple[int, int], str],
    outputs: Mapping[tuple[int, int], str],
    comments: Mapping[int, str] | None = None,
    prefix: str = "t",
    unit_inputs: frozenset[tuple[int, int]] | set = frozenset(),
    clamp_guard: str | None = None,
    exact_sums: bool = False,
    reserved: tuple[str, ...] = (),
) -> Emitted:
    """C statements computing `ops`.

    inputs : (input index, element) -> C expression reading it (e.g. "s->xh[0]").
    outputs : (output index, element) -> C lvalue to assign; every output element must be mapped.
        Inputs are read where used and each output is assigned as soon as its value exists
        (see `OpList.schedule`), so a target must not alias any input: write state updates to
        locals and commit them after the last read.
    comments : output index -> comment placed before that output's first assignment.
    unit_inputs : inputs that may be exactly 1 at run time; products with them get a bypass.
    clamp_guard : an output name: each value a clamp hides from it (`OpList.clamped_operands`)
        gets a bool `<name>_finite` right where it is computed, so the caller can check it
        without keeping the value alive to the end of the step (`Emitted.finite_flags`: C
        expressions true while finite; a clamped input is checked where it is read).
    exact_sums : additions and subtractions call kappa_add / kappa_sub (exact_sums.c.j2), which
        are a + b and a - b, correctly rounded like the library's, but on the AVR take a fast path
        where the result is exact: the time-critical step uses them, the setter need not.
    reserved : C names already in scope where the lines go (the function's parameters and
        locals): a named value never takes one of them (it gets a suffix, as repeated names do).
    """
    ops = prepare(ops)
    comments = dict(comments or {})
    expr: dict[int, str] = {}
    is_bool: dict[int, bool] = {}
    lines: list[str] = []
    libm: set[str] = set()
    helpers: set[str] = set()
    commented: set[int] = set()

    def assign(o: int, line: str) -> None:
        if o in comments and o not in commented:
            lines.append(f"/* {comments[o]} */")
            commented.add(o)
        lines.append(line)

    local = [op.kind not in ("input", "const", "output") for op in ops.ops]
    names = unique_names([c_identifier(op.name, "quantity name") if op.name and keep else None
                          for op, keep in zip(ops.ops, local)],
                         [f"{prefix}{k}" for k in range(len(ops.ops))], reserved)
    guarded = set(ops.clamped_operands(clamp_guard)) if clamp_guard else set()
    flags: list[str] = []
    used_sums = False
    for k, op in enumerate(ops.ops):
        if op.kind == "input":
            if op.port not in inputs:
                raise KeyError(f"{ops.name}: no C expression for input {ops.inputs[op.port[0]].name}[{op.port[1]}]")
            expr[k], is_bool[k] = inputs[op.port], False
            continue
        if op.kind == "const":
            expr[k], is_bool[k] = c_float(op.value, f"{ops.name}: constant"), False
            continue
        if op.kind == "output":
            target = outputs[op.port]
            value = expr[op.args[0]]
            if is_bool[op.args[0]]:
                value = f"({value} ? 1.0f : 0.0f)"
            assign(op.port[0], f"{target} = {value};")
            continue
        fmt, fn = _FORMATS[op.kind]
        if exact_sums and op.kind in _EXACT_SUMS:
            fmt = _EXACT_SUMS[op.kind]
            used_sums = True
        if op.kind == "constpow":
            fmt, fn = _constpow_format(ops.ops[op.args[1]].value if ops.ops[op.args[1]].kind == "const" else None)
        if fn:
            libm.add(fn)
        if op.kind in float_functions.HELPERS:
            helper = float_functions.HELPERS[op.kind]
            helpers.add(helper)
            libm.update(float_functions.LIBM_CALLS.get(helper, ()))
        bool_args = _BOOL_ARGS.get(op.kind, ())
        args = []
        for position, a in enumerate(op.args):
            text = expr[a]
            want_bool = position in bool_args
            if want_bool and not is_bool[a]:
                text = f"({text} != 0.0f)"
            elif not want_bool and is_bool[a]:
                text = f"({text} ? 1.0f : 0.0f)"
            args.append(text)
        name = names[k]
        ctype = "bool" if op.logical else "float"
        text = fmt.format(*args)
        if op.kind == "mul":
            units = [i for i, a in enumerate(op.args) if ops.ops[a].kind == "input" and ops.ops[a].port in unit_inputs]
            if units:
                one, other = args[units[0]], args[1 - units[0]]
                text = f"kappa_is_one({one}) ? {other} : {text}"
        lines.append(f"const {ctype} {name} = {text};")
        expr[k], is_bool[k] = name, op.logical
        if k in guarded:
            lines.append(f"const bool {name}_finite = kappa_finite({name});")
            flags.append(f"{name}_finite")
    for o, e in sorted(ops.zeros):
        assign(o, f"{outputs[(o, e)]} = 0.0f;")
    missing = [key for key in outputs if key not in {op.port for op in ops.ops if op.kind == "output"} | ops.zeros]
    if missing:
        raise KeyError(f"{ops.name}: outputs {missing} mapped but not computed")
    flags += [f"kappa_finite({expr[k]})" for k in sorted(guarded) if ops.ops[k].kind == "input"]
    return Emitted(tuple(lines), frozenset(libm), tuple(flags), used_sums, frozenset(helpers))


def prepare(ops: OpList) -> OpList:
    """The op list exactly as this back end emits it (and as its error model analyses it)."""
    return ops.simplify().reciprocal_divisions().merge_constant_factors().schedule()


def _constpow_format(exponent: float | None) -> tuple[str, str | None]:
    if exponent is not None:
        if exponent == 0.5:
            return "sqrtf({0})", "sqrtf"
        if exponent == -1.0:
            return "1.0f / {0}", None
        if exponent in (2.0, 3.0, 4.0):
            return " * ".join(["{0}"] * int(exponent)), None
    return "powf({0}, {1})", "powf"


# --------------------------------------------------------------------------- error model
def rounding_error_bound(ops: OpList, inputs, input_errors=None, unit: float = UNIT):
    """Forward bound on |float32 evaluation - exact value| of every output, per case.

    inputs : one array per input, shape (size,) or (size, N), the exact (float64) values.
    input_errors : matching arrays (or None) bounding how far the values the C code starts from
        are from `inputs` (e.g. |t - float32(t)| for tunables; 0 for inputs given in float32).

    Each correctly rounded op adds `unit` * |result|; errors propagate through each op by its
    Lipschitz factor over the error interval (mul: |b| ea + |a| eb + ea eb, div: (ea + |r| eb) /
    (|b| - eb), ...). Library functions get LIBM_ULPS units of max(|result|, 1) (sin, cos, tanh)
    or of |result|. Decisions (comparisons, fmin/fmax, if_else_zero) are assumed to go the same
    way as in exact arithmetic: `flips` marks the cases where a comparison's operands are closer
    than their error bounds, so the decision itself may differ.

    Returns (values, bounds, flips): values and bounds per output, shape (size, N); flips (N,).
    """
    ops = prepare(ops)
    arrays = [np.asarray(x, dtype=np.float64) for x in inputs]
    errors = [np.zeros_like(a) if input_errors is None or input_errors[i] is None
              else np.asarray(input_errors[i], dtype=np.float64) for i, a in enumerate(arrays)]
    shape = np.broadcast_shapes(*[a.shape[1:] for a in arrays]) if arrays else ()
    val: list = [None] * len(ops.ops)
    err: list = [None] * len(ops.ops)
    flips = np.zeros(shape, dtype=bool)
    out_v = [np.zeros((p.size,) + shape) for p in ops.outputs]
    out_e = [np.zeros((p.size,) + shape) for p in ops.outputs]
    lib = LIBM_ULPS * unit
    with np.errstate(all="ignore"):
        for k, op in enumerate(ops.ops):
            kind = op.kind
            if kind == "input":
                i, e = op.port
                val[k], err[k] = arrays[i][e], errors[i][e]
                continue
            if kind == "const":
                val[k] = np.float64(op.value)
                err[k] = np.float64(abs(op.value - float(np.float32(op.value))))
                continue
            if kind == "output":
                o, e = op.port
                out_v[o][e], out_e[o][e] = val[op.args[0]], err[op.args[0]]
                continue
            a = val[op.args[0]]
            ea = err[op.args[0]]
            b = val[op.args[1]] if len(op.args) > 1 else None
            eb = err[op.args[1]] if len(op.args) > 1 else None
            r = KIND_BY_NAME[kind].numpy(*[val[x] for x in op.args])
            ar = np.abs(r)
            if kind in ("add", "sub"):
                e_out = ea + eb + unit * ar
            elif kind == "mul":
                e_out = np.abs(b) * ea + np.abs(a) * eb + ea * eb + unit * ar
            elif kind == "div":
                e_out = (ea + ar * eb) / np.maximum(np.abs(b) - eb, 0.0) + unit * ar
            elif kind == "inv":
                e_out = ea / (np.abs(a) * np.maximum(np.abs(a) - ea, 0.0)) + unit * ar
            elif kind in ("neg", "fabs", "assign"):
                e_out = ea
            elif kind == "twice":
                e_out = 2.0 * ea
            elif kind == "sq" or (kind == "constpow" and np.all(b == 2.0)):
                e_out = 2.0 * np.abs(a) * ea + ea * ea + unit * ar
            elif kind == "sqrt":
                e_out = ea / (np.sqrt(np.abs(a)) + np.sqrt(np.maximum(a - ea, 0.0))) + unit * ar
            elif kind == "exp":
                e_out = ar * np.expm1(ea) + lib * ar
            elif kind == "log":
                e_out = ea / np.maximum(np.abs(a) - ea, 0.0) + lib * ar
            elif kind in ("sin", "cos", "tanh", "atan"):
                e_out = ea + lib * np.maximum(ar, 1.0)
            elif kind == "tan":
                e_out = ea * (1.0 + (ar + ea) ** 2) + lib * np.maximum(ar, 1.0)
            elif kind in ("sinh", "cosh"):
                e_out = np.cosh(np.abs(a) + ea) * ea + lib * ar
            elif kind in ("pow", "constpow"):
                e_out = ar * (np.abs(b / a) * ea + np.abs(np.log(np.abs(a))) * eb) * (1.0 + 1e-3) + lib * ar
            elif kind in ("asin", "acos"):
                e_out = ea / np.sqrt(np.maximum(1.0 - (np.abs(a) + ea) ** 2, 0.0)) + lib * np.maximum(ar, 1.0)
            elif kind == "atan2":
                rr = np.maximum(np.hypot(a, b) - np.hypot(ea, eb), 0.0)
                e_out = np.hypot(ea, eb) / rr + lib * np.maximum(ar, 1.0)
            elif kind in ("fmin", "fmax"):
                # a clear decision passes on the chosen operand's error; a near tie either's
                gap = (a - b) if kind == "fmax" else (b - a)
                e_out = np.where(gap > ea + eb, ea, np.where(-gap > ea + eb, eb, np.maximum(ea, eb)))
            elif kind in ("lt", "le", "eq", "ne"):
                flips |= np.broadcast_to(np.abs(a - b) <= ea + eb, shape)
                e_out = np.zeros_like(ar)
            elif kind in ("floor", "ceil", "sign"):
                flips |= np.broadcast_to(np.abs(a - np.round(a)) <= ea if kind != "sign" else np.abs(a) <= ea,
                                         shape)
                e_out = np.zeros_like(ar)
            elif kind in ("not", "and", "or"):
                e_out = np.zeros_like(ar)
            elif kind == "if_else_zero":
                e_out = np.where(a != 0, eb, 0.0)
            else:  # pragma: no cover - every kind of sx_ops.KINDS is handled above
                raise NotImplementedError(kind)
            val[k], err[k] = r, e_out
    # the float64 reference is itself rounded: far below float32's unit, allow for it
    out_e = [e * (1.0 + 2.0**-28) for e in out_e]
    return out_v, out_e, flips
