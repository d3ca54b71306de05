"""The fixed-point design of a spec's step: boxes, ranges, word lengths, the proven bound.

`FixedDesign(spec, options, fixed_options).chosen` runs the whole analysis:

1. the step's op list (u, state_next, u_unc, estimate; kappa = u / u_unc is only reported and
   is computed outside the step, in float) and the derived-constants op list;
2. the tunable box (every tunable `derived` depends on, over its declared [min, max]) is
   partitioned (`FixedOptions.splits`, geometric for h, eps and Ts); the default tunables are
   one more (point) box, so the bound at the defaults is reported too;
3. per box: the derived constants' ranges (with a finer split along each constant's own
   tunables, so h or Ts appearing twice does not blow the interval up) and their float32
   evaluation error; then the ranges of every node of the step with the declared signal ranges,
   the declared ESO state box and those derived ranges (`codegen.fixed.ranges`);
4. word lengths (16 or 32 bits per value) by a greedy descent from all-32-bit that keeps two
   budgets at the default tunables, minimising `CostModel` cycles: the one-step torque bound,
   and the torque drift the stored state's rounding can build up over time through the ESO's
   error dynamics (`accumulation_gains`: a rounded integrator drifts, and the ESO turns a
   velocity bias into a perturbation estimate). A coarse narrowing whose floor is a large part
   of that drift rounds to nearest instead (`nearest_roundings`). Fraction lengths follow from
   the proven ranges (`codegen.fixed.formats`), then move by up to 7 bits where that makes
   shifts byte-aligned, or by a whole byte where a 32 x 16 product's wide factor then fits 24
   bits (`align`);
5. the rounding-error bound and the overflow proof over every box (`codegen.fixed.error_bound`).

The ESO state box is declared here, from the spec's ranges widened by `state_margin`: x1 in the
position range, x2 in the velocity range, x3 = eta / b in the eta range divided by |b| (x3 is
(eta - f_nom) / b when model-assisted, so its box is widened by |f_nom| / |b|). One step from
inside that box can leave it (the innovation limit times the observer gains, or without a limit
a whole position range times them); the generated code then saturates the stored state to the
box, and the report says by how much the real next state can exceed it, so the bound states both
the arithmetic error and the saturation part.

The ESO's innovation limit (ControllerOptions.innovation_limit) is part of the spec's step, so
the analysis proves the innovation's range from it: +-0.05 rad instead of the +-7 rad two position
boxes allow, which lets the observer's products be 16 x 16 bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.fixed import error_bound, program as prog
from kappa.codegen.fixed.progress import report
from kappa.codegen.fixed.fixed_c import headroom
from kappa.codegen.fixed.formats import CostModel
from kappa.codegen.fixed.ranges import (Interval, RangeError, evaluate_intervals, input_dependencies,
                                        tunable_partition)
from kappa.codegen.spec import PlantSpec
from kappa.codegen.sx_ops import OpList, from_function

#: the outputs of the fixed step (kappa is computed outside the step from u and u_unc)
FIXED_OUTPUTS = ("u", "state_next", "u_unc", "estimate")
SIGNAL_RANGES = {"y": "position", "gyro": "velocity", "r": "position", "rd": "velocity", "rdd": "acceleration"}
STATE_RANGES = ("position", "velocity", "eta")

DEFAULT_SPLITS = {"prediction_time": 8, "observer_eps": 8, "sample_time": 8, "control_weight": 4,
                  "torque_limit": 2}
FINE_SPLITS = 6  # extra split of each box along a derived constant's own tunables


#: word length of the signal inputs y, gyro, r, rd, rdd (kappa_input_q_t holds them as int16)
SIGNAL_WORD = 16


@dataclass(frozen=True)
class FixedOptions:
    """Choices of the fixed-point design (not of the controller); the defaults are the design
    `kappa generate --numeric fixed` writes.

    state_margin : the ESO state box is each declared range widened by this fraction of its
        half-width on both sides.
    u_budget_fraction : target of the torque bound, as a fraction of the largest torque limit.
    budget_scope : "default" (the budget holds at the default tunables, the bound over the
        whole tunable box is reported) or "all" (the budget holds over the whole box).
    splits : cells per tunable in the partition of the tunable box.
    words : forced word lengths, op position -> 16/32 (after the greedy choice).
    greedy : search word lengths (False: all 32 bits, then `words`).
    search_width : feasible narrowings compared per step of the search.
    align : move fraction lengths for byte-aligned shifts (`FixedDesign.align`).
    saturate_inputs : kappa_step_q clamps its inputs to their declared ranges (the premise of
        the proof holds by construction instead of by contract; about 20 cycles per input). The
        float API kappa_step always clamps when it converts.
    avr_asm : inline MULS/MULSU products on the AVR (else avr-gcc's library calls).
    step_asm : on the AVR, kappa_step_q is the AVR assembly codegen.fixed.avr_asm generates from
        the same program (about half the cycles of avr-gcc's code for the C step); the C step
        is kept for every other target, for programs the assembly does not cover, and with
        -DKAPPA_STEP_C.
    drift_budget_fraction : target of the persistent torque offset (`accumulated_u_error`:
        what the stored state's rounding can build up over time, plus the torque's own
        rounding, at the defaults), as a fraction of the largest torque limit; None: not a
        target. It is ten times tighter than the one-step budget because a steady offset du
        moves the tracking error by about b du h^2 / 2 (eq. 14): 0.86 mrad per mN m for the
        lever arm at h = 0.2 s, while a one-step error is not repeated. (With the torque
        rounding left out of this budget, a design with a Q7.8 torque met the one-step budget
        and tracked fig. 12 25 % worse than float. With the innovation limit and `nearest_share`,
        measured on fig. 12: the fixed trajectory is 2.1 % of the float run's tracking error
        from it at 0.001 (590 cycles), 3.0 % at 0.0015 (581), 5.3 % at 0.002 (567), and without
        this budget (537) the loop is lost; the closed-loop test allows 5 %.)
    nearest_share : a 16-bit value narrowed from 32 bits by a byte or more rounds to nearest
        instead of down when that alone takes this share off the drift bound
        (`nearest_roundings`); None: only the torque rounds to nearest. For the lever arm it is
        the velocity error rd - xh2 (Q6.9, LSB 2 mrad/s): its floor's bias is k_v 2^-10 N m, the
        largest term of the drift bound. Measured on fig. 12 with it (4 cycles): 2.1 % instead
        of 5.2 % of the float run's tracking error, at a drift bound of 0.00066 instead of
        0.00089.
    range_budget_fraction : target of the torque bound over the whole tunable box (every
        sub-box), as a fraction of the largest torque limit; None: only reported.
    saturation_give : a stored 32-bit state saturates to the largest box inside its state box
        whose bounds are whole multiples of its top byte's step, if that gives up at most this
        share of the box's half-width (program.aligned_saturation); None: to the state box
        itself. The top byte alone then decides the saturation. For the lever arm: x1 to
        +-3.875 rad (box +-3.93), x2 to +-25 rad/s (the box), x3 to +-2.75 N m (box +-2.91).
    """

    state_margin: float = 0.25
    u_budget_fraction: float = 0.01
    budget_scope: str = "default"
    splits: dict = field(default_factory=lambda: dict(DEFAULT_SPLITS))
    words: dict = field(default_factory=dict)
    greedy: bool = True
    search_width: int = 3
    align: bool = True
    saturate_inputs: bool = False
    avr_asm: bool = True
    step_asm: bool = True
    drift_budget_fraction: float | None = 0.001
    nearest_share: float | None = 0.25
    range_budget_fraction: float | None = 0.05
    saturation_give: float | None = 0.1


@dataclass
class Analysis:
    """Everything the analysis knows about one design (one word-length choice)."""

    program: prog.FixedProgram
    errors: error_bound.NodeErrors
    errors_float_api: error_bound.NodeErrors
    checks: list[error_bound.ContainerCheck]
    cost: float
    boxes: np.ndarray | None = None  # the tunable boxes analysed (None: all)
    drops: dict = field(default_factory=dict)  # fraction bits dropped per op (byte alignment)
    nearest: frozenset = frozenset()  # ops whose result rounds to nearest (`nearest_roundings`)
    words: dict = field(default_factory=dict)  # the word lengths analysed (op -> 16/32)
    state_words: tuple = ()
    shifts: list = field(default_factory=list)  # error_bound.ShiftCheck of every shift the C makes


def _choice_key(words: dict, state_words: tuple, drops: dict | None, nearest: frozenset) -> tuple:
    """A hashable key of one word-length / alignment / rounding choice."""
    return (tuple(sorted(words.items())), tuple(state_words), tuple(sorted((drops or {}).items())),
            frozenset(nearest))


#: entries a memo table keeps (the oldest go first): a program is about 10 kB; an analysis
#: holds error intervals over every tunable box, about 17 MB for the lever arm, so only the last
#: few (the searches ask again for the one they just accepted)
MEMO_SIZE = 256
ANALYSIS_MEMO = 4


def _trim(memo: dict, size: int = MEMO_SIZE) -> None:
    while len(memo) > size:
        del memo[next(iter(memo))]


class FixedDesign:
    """The analysis of one spec + controller options; see the module docstring."""

    def __init__(self, spec: PlantSpec, options: ControllerOptions | None = None,
                 fixed: FixedOptions | None = None) -> None:
        self.controller = Controller(spec, options)
        self.spec = self.controller.spec
        self.options = self.controller.options
        self.fixed = fixed or FixedOptions()
        self.context = f"spec {self.spec.name!r}"
        self.cost_model = CostModel()

    # ----------------------------------------------------------------- op lists
    @cached_property
    def step_ops(self) -> OpList:
        ops = from_function(self.controller.named_step(), self.context)   # names reach the C (Op.name)
        return ops.select_outputs(FIXED_OUTPUTS).simplify().absorb_negations().schedule()

    @cached_property
    def derived_ops(self) -> OpList:
        return from_function(self.controller.derived, self.context).simplify()

    @cached_property
    def port(self) -> dict[str, int]:
        return {p.name: i for i, p in enumerate(self.step_ops.inputs)}

    @cached_property
    def out_port(self) -> dict[str, int]:
        return {p.name: i for i, p in enumerate(self.step_ops.outputs)}

    # ----------------------------------------------------------------- boxes
    @cached_property
    def tunable_dims(self) -> list[str]:
        """Tunables the derived constants depend on (the others do not enter the step)."""
        deps = input_dependencies(self.derived_ops)
        used = sorted({e for d in deps.values() for _, e in d})
        names = self.controller.tunable_names
        return [names[e] for e in used]

    @cached_property
    def tunable_bounds(self) -> dict[str, tuple[float, float]]:
        """Per used tunable: every float32 value the C's kappa_param_set accepts, [min, max]
        widened to the float32 literals of the bounds (0.98f is a little above 0.98)."""
        out = {}
        for n in self.tunable_dims:
            t = self.spec.tunable(n)
            lo, hi = float(np.float32(t.min)), float(np.float32(t.max))
            out[n] = (min(lo, t.min), max(hi, t.max))
        return out

    @cached_property
    def tunable_boxes(self):
        """(partition Box of the tunable box, index of the default point box = last)."""
        box = tunable_partition(self.tunable_bounds, self.fixed.splits)
        default = {n: float(np.float32(self.spec.tunable(n).default)) for n in self.tunable_dims}
        for n in self.tunable_dims:
            box.lo[n] = np.append(box.lo[n], default[n])
            box.hi[n] = np.append(box.hi[n], default[n])
        return box

    def box_index(self, tunables: dict[str, float]) -> int:
        """Index of a partition box that contains these tunable values (a face belongs to both)."""
        box = self.tunable_boxes
        inside = np.ones(self.n_boxes - 1, dtype=bool)
        for n in self.tunable_dims:
            v = float(tunables[n])
            inside &= (box.lo[n][:-1] <= v) & (v <= box.hi[n][:-1])
        hits = np.flatnonzero(inside)
        if not hits.size:
            raise ValueError(f"tunables {tunables} are outside the analysed box")
        return int(hits[0])

    @property
    def n_boxes(self) -> int:
        return self.tunable_boxes.size

    @property
    def default_box(self) -> int:
        return self.n_boxes - 1

    def _derived_input_box(self, lo: dict, hi: dict) -> dict:
        names = self.controller.tunable_names
        box = {}
        for j, n in enumerate(names):
            t = self.spec.tunable(n)
            if n in lo:
                box[(0, j)] = (lo[n], hi[n])
            else:
                box[(0, j)] = (float(np.float32(t.default)),) * 2
        return box

    @cached_property
    def derived_ranges(self) -> tuple[list[Interval], list[np.ndarray]]:
        """Per derived constant: its interval and float32 error bound, per tunable box."""
        ops = self.derived_ops
        box = self.tunable_boxes
        deps = input_dependencies(ops)
        names = self.controller.tunable_names
        out_op = {op.port: op.args[0] for op in ops.ops if op.kind == "output"}
        n_derived = ops.outputs[0].size
        # constants over the same tunables share one pass over their sub-cells (the same
        # intervals, evaluated once instead of once per constant)
        groups: dict[tuple[str, ...], list[int]] = {}
        for j in range(n_derived):
            if (0, j) in out_op:
                groups.setdefault(tuple(sorted({names[e] for _, e in deps.get((0, j), set())})), []).append(j)
        found: dict[int, tuple] = {}
        for g, (dims, members) in enumerate(groups.items()):
            report("ranges of the derived constants", g, len(groups))
            fine = FINE_SPLITS if dims else 1
            hulls = self._fine_derived(ops, box, list(dims), fine, [out_op[(0, j)] for j in members])
            found.update(zip(members, hulls))
        ranges: list[Interval] = []
        errors: list[np.ndarray] = []
        for j in range(n_derived):
            if j not in found:  # a structural zero
                z = np.zeros(box.size)
                ranges.append(Interval(z, z.copy()))
                errors.append(z.copy())
                continue
            lo, hi, err = found[j]
            ranges.append(Interval(lo, hi))
            errors.append(err)
        return ranges, errors

    def _fine_derived(self, ops: OpList, box, dims: list[str], fine: int, ks: list[int]) -> list[tuple]:
        """Per derived op k in ks: the hull (lo, hi, float32 error) of its interval over
        `fine`^len(dims) sub-cells of every box."""
        grids = np.meshgrid(*[np.arange(fine) for _ in dims], indexing="ij") if dims else []
        cells = [g.ravel() for g in grids]
        n_cells = len(cells[0]) if dims else 1
        acc = [(np.full(box.size, np.inf), np.full(box.size, -np.inf), np.zeros(box.size)) for _ in ks]
        for c in range(n_cells):
            lo, hi = dict(box.lo), dict(box.hi)
            for d, cell in zip(dims, cells):
                a, b = box.lo[d], box.hi[d]
                geometric = (a > 0) & (b > 2 * a)
                i = cell[c]
                with np.errstate(divide="ignore", invalid="ignore"):
                    ga = np.where(geometric, a * (b / np.where(a > 0, a, 1)) ** (i / fine), a + (b - a) * i / fine)
                    gb = np.where(geometric, a * (b / np.where(a > 0, a, 1)) ** ((i + 1) / fine),
                                  a + (b - a) * (i + 1) / fine)
                lo[d] = np.where(i == 0, a, ga)
                hi[d] = np.where(i == fine - 1, b, gb)
            iv = evaluate_intervals(ops, self._derived_input_box(lo, hi), context=self.context)
            fe = error_bound.float32_errors(ops, iv)
            acc = [(np.minimum(lo_acc, iv[k].lo), np.maximum(hi_acc, iv[k].hi), np.maximum(err_acc, fe[k]))
                   for k, (lo_acc, hi_acc, err_acc) in zip(ks, acc)]
        return acc

    @cached_property
    def state_ranges(self) -> tuple[tuple[float, float], ...]:
        """The declared ESO state box (see the module docstring)."""
        out = []
        for e, key in enumerate(STATE_RANGES):
            r = self.spec.ranges[key]
            c, half = 0.5 * (r.min + r.max), 0.5 * (r.max - r.min)
            if e == 2 and self.options.model_assisted:
                half += self.nominal_drift_bound
            if e == 2:  # the third state is kept in torque units, eta / b
                c, half = c / self.spec.b_nominal, half / abs(self.spec.b_nominal)
            half *= 1.0 + self.fixed.state_margin
            out.append((c - half, c + half))
        return tuple(out)

    @cached_property
    def nominal_drift_bound(self) -> float:
        """max |f_nom(x1, x2)| over the declared position and velocity ranges (sound)."""
        import casadi as ca

        x1, x2 = ca.SX.sym("x1"), ca.SX.sym("x2")
        fn = ca.Function("f_nom", [x1, x2], [self.spec.nominal_drift(x1, x2)],
                         [self.spec.position.name(), self.spec.velocity.name()], ["f_nom"])
        ops = from_function(fn, self.context)
        p, v = self.spec.ranges["position"], self.spec.ranges["velocity"]
        iv = evaluate_intervals(ops, {(0, 0): (p.min, p.max), (1, 0): (v.min, v.max)}, context=self.context)
        k = next(op.args[0] for op in ops.ops if op.kind == "output")
        return float(np.max(iv[k].mag)) if ops.ops[k].kind != "const" else abs(ops.ops[k].value)

    def signal_range(self, name: str) -> tuple[float, float]:
        r = self.spec.ranges[SIGNAL_RANGES[name]]
        return r.min, r.max

    @cached_property
    def step_boxes(self) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
        boxes: dict = {}
        n = self.n_boxes
        for name, i in self.port.items():
            size = self.step_ops.inputs[i].size
            if name == "state":
                for e in range(size):
                    lo, hi = self.state_ranges[e]
                    boxes[(i, e)] = (np.full(n, lo), np.full(n, hi))
            elif name == "derived":
                ranges, _ = self.derived_ranges
                for e in range(size):
                    boxes[(i, e)] = (ranges[e].lo, ranges[e].hi)
            else:
                lo, hi = self.signal_range(name)
                boxes[(i, 0)] = (np.full(n, lo), np.full(n, hi))
        return boxes

    @cached_property
    def input_names(self) -> dict[tuple[int, int], str]:
        names = {}
        for name, i in self.port.items():
            size = self.step_ops.inputs[i].size
            for e in range(size):
                if name == "derived":
                    names[(i, e)] = f"derived.{self.controller.derived_names[e]}"
                elif size > 1:
                    names[(i, e)] = f"{name}[{e}]"
                else:
                    names[(i, e)] = name
        return names

    @cached_property
    def step_intervals(self) -> list[Interval | None]:
        self.step_boxes
        report("ranges of the step", 0, 1)
        return evaluate_intervals(self.step_ops, self.step_boxes, self.input_names, self.context)

    # ----------------------------------------------------------------- planning
    @cached_property
    def real_magnitudes(self) -> dict[int, float]:
        """Per op: max |real value| over every box (what `magnitudes` starts from)."""
        return {k: float(np.max(iv.mag)) for k, iv in enumerate(self.step_intervals) if iv is not None}

    def magnitudes(self, errors: error_bound.NodeErrors | None = None,
                   program: prog.FixedProgram | None = None, boxes: np.ndarray | None = None) -> dict[int, float]:
        """Per op: bound on |real + error| over the boxes (all boxes for the real part)."""
        mags = dict(self.real_magnitudes)
        if errors is not None and program is not None:
            values = error_bound.value_intervals(program, errors)
            for k, i in program.node_of_op().items():
                peak = float(np.max(np.maximum(np.abs(values[i][0]), np.abs(values[i][1]))))
                mags[k] = max(mags[k], peak) * (1.0 + 2.0**-20)
        return mags

    def plan(self, words: dict[int, int], state_words: tuple[int, ...], mags: dict[int, float],
             drops: dict[int, int] | None = None, caps: dict[int, int] | None = None,
             nearest: frozenset = frozenset()) -> prog.Plan:
        ops = self.step_ops
        input_mag, input_word = {}, {}
        for k, op in enumerate(ops.ops):
            if op.kind == "input":
                input_mag[op.port] = mags[k]
                input_word[op.port] = words.get(k, 16)
        rounding = {}
        for k, op in enumerate(ops.ops):
            if op.kind == "output" and op.port[0] in (self.out_port["u"],):
                rounding[op.args[0]] = "nearest"
        rounding.update({k: "nearest" for k in nearest})
        return prog.Plan(
            magnitude=mags, word=dict(words), state_ranges=self.state_ranges, state_words=state_words,
            input_magnitude=input_mag, input_word=input_word, rounding=rounding,
            state_port=self.port["state"], state_output=self.out_port["state_next"],
            state_frac_cap=dict(caps or {}), unit_ports=self.unit_ports,
            frac_drop=dict(drops or {}), saturation_give=self.fixed.saturation_give,
        )

    @cached_property
    def unit_ports(self) -> frozenset:
        """Derived constants that are exactly 1 at the defaults and never above 1 over the
        tunable box (kappa_w with w = 0, eq. 11): products with them get a bypass when the
        quantised constant is exactly 1 (x * 1 = x, exact). The setter caps them at 1, which
        only moves them toward their real value; the cap lets the AVR test the top byte alone.
        (The tolerance is the interval arithmetic's outward rounding of 1.)"""
        d = self.port["derived"]
        values = self.controller.derived_values()
        ranges, _ = self.derived_ranges
        return frozenset((d, e) for e, v in enumerate(values)
                         if float(v) == 1.0 and float(np.max(ranges[e].hi)) <= 1.0 + 1e-12)

    def unit_cap(self, port: tuple[int, int], fmt) -> int | None:
        """The setter's cap of a unit port in fmt: its integer of 1 (None for other ports, or
        where 1 does not fit fmt and the product has no bypass)."""
        return prog.unit_q(fmt) if port in self.unit_ports else None

    def input_errors(self, program: prog.FixedProgram, float_api: bool) -> dict:
        """Errors of the integer inputs: derived constants always, signals with the float API."""
        out = {}
        d = self.port["derived"]
        memo = self._memo("input_errors")
        for port, fmt in program.input_formats.items():
            i, e = port
            if i == d:
                # rounded to nearest; the torque bounds toward zero, by one step of the torque
                # output (torque_bound_step), and inside [U_min, U_max]
                step = self.torque_bound_step(program, fmt) if self.controller.derived_names[e] in ("u_lo", "u_hi") \
                    else None
                if (port, fmt, step) not in memo:
                    memo[(port, fmt, step)] = self._derived_input_error(e, fmt, step)
                out[port] = memo[(port, fmt, step)]
            elif float_api and i != self.port["state"]:
                h = 0.5 * fmt.lsb
                out[port] = (np.full(self.n_boxes, -h), np.full(self.n_boxes, h))
        return out

    def _derived_input_error(self, e: int, fmt, step: int | None) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) per box of derived constant e's quantised integer in fmt minus its real
        value (step: the torque bounds' rounding step, None for the others)."""
        _, derr = self.derived_ranges
        port = (self.port["derived"], e)
        lsb = 0.5 * fmt.lsb if step is None else step * fmt.lsb
        m = derr[e] + lsb
        lo, hi = -m, m
        # a point box (the defaults): when every float32 value within the setter's error
        # rounds to the same integer, the quantisation error is that integer's, exactly
        r = self.derived_ranges[0][e]
        c = 0.5 * (r.lo + r.hi)
        width = 0.5 * (r.hi - r.lo)
        cap = self.unit_cap(port, fmt)
        cap = fmt.qmax if cap is None else cap
        q_lo = np.minimum(fmt.quantise_array(c - derr[e] - width), cap)
        q_hi = np.minimum(fmt.quantise_array(c + derr[e] + width), cap)
        name = self.controller.derived_names[e]
        exact = (q_lo == q_hi) & (width <= 1e-9 * np.maximum(np.abs(c), 1e-300)) & \
            (name not in ("u_lo", "u_hi"))
        qv = q_lo * fmt.lsb
        lo = np.where(exact, qv - r.hi, lo)
        hi = np.where(exact, qv - r.lo, hi)
        return lo, hi

    def quick_lower(self, words: dict, state_words: tuple, drops: dict | None = None,
                    nearest: frozenset = frozenset()):
        """Lower with formats from the real ranges and the stored state no finer than the value
        stored into it (no error analysis): what `analyse` starts from, and what the word-length
        search ranks by. Returns (program, state fraction caps)."""
        program, caps, _ = self._quick_lower(words, state_words, drops, nearest)
        return program, caps

    def _quick_lower(self, words: dict, state_words: tuple, drops: dict | None, nearest: frozenset):
        """`quick_lower`, remembered per word-length choice (the searches ask for the same one
        many times), with whether the program is the lowering with the returned caps."""
        key = _choice_key(words, state_words, drops, nearest)
        memo = self._memo("quick_lower")
        if key not in memo:
            mags = self.real_magnitudes
            caps: dict[int, int] = {}
            exact = False
            for _ in range(3):
                program = prog.lower(self.step_ops, self.plan(words, state_words, mags, drops, caps, nearest),
                                     self.context)
                src = {e: program.nodes[program.nodes[n].args[0]].fmt.f for e, n in enumerate(self.state_nodes(program))}
                if all(program.state_formats[e].f <= src[e] for e in src):
                    exact = True
                    break
                caps = {e: min(src[e], program.state_formats[e].f) for e in src}
            memo[key] = (program, caps, exact)
            _trim(memo)
        program, caps, exact = memo[key]
        return program, dict(caps), exact

    def quick_cost(self, words: dict, state_words: tuple, drops: dict | None = None,
                   nearest: frozenset = frozenset()) -> float:
        """CostModel cycles of `quick_lower`'s program (what the searches rank by), remembered."""
        key = _choice_key(words, state_words, drops, nearest)
        memo = self._memo("quick_cost")
        if key not in memo:
            memo[key] = self.cost(self.quick_lower(words, state_words, drops, nearest)[0])
            _trim(memo, 16 * MEMO_SIZE)
        return memo[key]

    def _memo(self, name: str) -> dict:
        """A per-design memo table (not part of the design: the disk cache leaves them out)."""
        memos = self.__dict__.setdefault("_memos", {})
        return memos.setdefault(name, {})

    def intervals_of(self, boxes: np.ndarray | None) -> list[Interval | None]:
        if boxes is None:
            return self.step_intervals
        return [None if iv is None else Interval(iv.lo[boxes], iv.hi[boxes]) for iv in self.step_intervals]

    def input_errors_of(self, program, float_api: bool, boxes: np.ndarray | None) -> dict:
        errs = self.input_errors(program, float_api)
        if boxes is None:
            return errs
        return {p: (np.broadcast_to(lo, (self.n_boxes,))[boxes], np.broadcast_to(hi, (self.n_boxes,))[boxes])
                for p, (lo, hi) in errs.items()}

    def analyse(self, words: dict[int, int], state_words: tuple[int, ...], boxes: np.ndarray | None = None,
                iterations: int = 4, drops: dict[int, int] | None = None,
                nearest: frozenset = frozenset()) -> Analysis:
        """Lower with these word lengths, formats from the ranges (+ errors), and bound it.

        boxes : analyse these tunable boxes only (a quick look during the word-length search);
            None: all of them (the proof). Formats always come from the hull over all boxes.
        """
        key = (_choice_key(words, state_words, drops, nearest), iterations,
               None if boxes is None else np.asarray(boxes).tobytes())
        memo = self._memo("analyse")
        if key in memo:
            return memo[key]
        intervals = self.intervals_of(boxes)
        program, caps, exact = self._quick_lower(words, state_words, drops, nearest)
        mags = None  # the real magnitudes, with which quick_lower's program was lowered
        for _ in range(iterations):
            if mags is not None or not exact:  # else quick_lower's program is this lowering
                plan = self.plan(words, state_words, self.real_magnitudes if mags is None else mags, drops, caps,
                                 nearest)
                program = prog.lower(self.step_ops, plan, self.context)
            errors = error_bound.propagate(program, intervals, self.input_errors_of(program, False, boxes))
            checks = error_bound.overflow_checks(program, errors)
            if all(c.ok for c in checks):
                break
            mags = self.magnitudes(errors, program, boxes)
        errors_f = error_bound.propagate(program, intervals, self.input_errors_of(program, True, boxes))
        analysis = Analysis(program, errors, errors_f, checks, self.cost(program), boxes, dict(drops or {}),
                            nearest, dict(words), tuple(state_words), error_bound.shift_checks(program))
        memo[key] = analysis
        _trim(memo, ANALYSIS_MEMO)
        return analysis

    # ----------------------------------------------------------------- cost and budget
    def cost(self, program: prog.FixedProgram) -> float:
        c = self.cost_model
        total = 0.0
        used = set()
        for n in program.nodes:
            used.update(n.args)
        for i, n in enumerate(program.nodes):
            k = n.kind
            if k in ("state", "in"):
                total += c.load(n.fmt.w)
            elif k == "mul":
                a, b = (prog.operand_bits(program, n, j) for j in range(2))
                total += c.mul(a, b) + sum(c.shift(s, 32) for s in n.align)
                if not (n.fmt.w == 16 and n.post == -16):  # the high word of a product is free
                    total += c.shift(n.post, 32, headroom(n, n.work_f, 32))
                total += c.load(program.nodes[n.args[0]].fmt.w) if program.nodes[n.args[0]].kind == "const" else 0
            elif k in ("add", "sub", "fmin", "fmax"):
                total += c.add(n.work) + (c.compare(n.work) if k in ("fmin", "fmax") else 0)
                for j, s in zip(n.args, n.align):
                    total += c.shift(s, n.work) + (c.widen if program.nodes[j].fmt.w < n.work else 0)
                if not (n.fmt.w == 16 and n.work == 32 and n.post == -16):
                    total += c.shift(n.post, n.work, headroom(n, n.work_f, n.work))
            elif k in ("neg", "fabs"):
                total += c.add(n.fmt.w)
            elif k in ("sin", "cos", "tanh"):
                total += c.table + c.m16
            elif k == "div":
                total += 600.0
            elif k == "sat":
                total += 2 * c.compare(32) + c.shift(n.post, 32) + c.load(n.fmt.w)
        for port, i in program.outputs.items():
            total += c.load(program.nodes[i].fmt.w)
        return total

    @property
    def u_budget(self) -> float:
        lo, hi = self.spec.input_bounds
        return self.fixed.u_budget_fraction * max(-lo, hi, self.spec.tunable("torque_limit").max)

    def u_node(self, program: prog.FixedProgram) -> int:
        return program.outputs[(self.out_port["u"], 0)]

    def torque_bound_step(self, program: prog.FixedProgram, bound_fmt) -> int:
        """The integer step (a power of two) to which the setter rounds u_lo and u_hi, toward
        zero: one LSB of the torque output. A clamped torque rounded to its output format can
        then reach a bound but never pass it, and the bound never passes the torque limit."""
        return 2 ** max(0, bound_fmt.f - program.nodes[self.u_node(program)].fmt.f)

    def state_nodes(self, program: prog.FixedProgram) -> list[int]:
        o = self.out_port["state_next"]
        return [program.outputs[(o, e)] for e in range(self.step_ops.outputs[o].size)]

    @cached_property
    def _linearised_eso(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(g, A, values) at rest at the default tunables: g the Jacobian of kappa_w u_unc in the
        stored state, A the update's Jacobian in the prior (the ESO's error dynamics, y and the
        torque held), values the derived constants. At rest the innovation is 0, inside any
        innovation limit, so the unclamped ESO is the linearisation."""
        import casadi as ca

        from kappa.codegen import observer

        form = self.options.discretisation
        names = self.controller.derived_names
        values = self.controller.derived_values()
        c = {n: ca.DM(float(v)) for n, v in zip(names, values)}
        prior, y, v = ca.SX.sym("prior", 3), ca.SX.sym("y"), ca.SX.sym("v")
        est = observer.estimate(form, prior, y, c)
        nxt = observer.update(form, prior, est, y, v, c)
        a = np.array(ca.evalf(ca.substitute(ca.jacobian(nxt, prior), ca.vertcat(prior, y, v), ca.DM.zeros(5))))
        step = self.controller.step
        state = ca.SX.sym("state", 3)
        args = [state] + [ca.DM(0.0)] * 5 + [ca.DM(values)]
        u_unc = step(*args)[3]
        kw = float(values[names.index("law_kappa_w")]) if "law_kappa_w" in names else 1.0
        # linear in the state for the plain law; with a nominal model that depends on the
        # estimated velocity, linearised at rest (an approximation, stated in the report)
        jac = ca.Function("g", [state], [ca.jacobian(u_unc, state)])
        g = kw * np.array(jac(ca.DM.zeros(3))).ravel()
        return g, a, values

    @cached_property
    def _drift_rows(self) -> np.ndarray:
        """g A^m for m = 0, 1, ... until negligible, (M, 3): row m is how an error made in the
        stored state m steps ago moves the torque now (inf if the series does not settle)."""
        g, a, _ = self._linearised_eso
        rows, total = [], np.zeros(3)
        row = g.copy()
        for _ in range(200_000):
            rows.append(row)
            total += np.abs(row)
            row = row @ a
            if np.max(np.abs(row)) <= 1e-12 * max(np.max(total), 1e-300):
                return np.array(rows)
        return np.full((1, 3), np.inf)

    @cached_property
    def accumulation_gains(self) -> np.ndarray:
        """Per stored-state element: how much torque a bounded rounding of that element, made
        at every step, can add up to over time (ℓ1 gain), at the default tunables.

        Stored-state errors d_k of the fixed ESO against the real one on the same measurements
        and torques obey d_{k+1} = A d_k + delta_k with A the observer's error dynamics (the
        update's Jacobian in the prior with y and the torque held: linear, eigenvalues inside the
        unit circle), and the torque (before the clamp, which does not increase differences)
        moves by g E d_k, g E the Jacobian of kappa_w u_unc in the prior. So
        |du_k| <= sum_m |g E A^m| |delta| for every sequence |delta_k| <= |delta|: this catches
        the slow drift of a rounded integrator (a biased x2 becomes a biased eta estimate),
        which a one-step bound does not. (With a model-assisted law whose nominal model depends
        on the estimated velocity, g and A are linearised at rest.)
        """
        return np.abs(self._drift_rows).sum(axis=0) * (1 + 1e-9)

    @cached_property
    def state_sensitivities(self) -> dict[int, np.ndarray]:
        """op position -> d(state_next)/d(that op's value), at rest at the default tunables,
        with the applied torque held (the plant and both observers see the same torque).

        A rounding made at one op reaches the stored state along its own paths: an innovation
        rounded once enters x1, x2 and x3 through the observer gains together, as a measurement
        error would, which is far smaller over time than three independent state roundings.
        Finite differences of the op list (exact here: the step is linear at rest, the clamp
        inactive).
        """
        ops = self.step_ops
        _, _, derived = self._linearised_eso
        cases = [k for k, op in enumerate(ops.ops) if op.kind not in ("output", "const", "input")]
        n = 1 + len(cases)
        column = {k: j + 1 for j, k in enumerate(cases)}
        h = 1e-7
        inputs = []
        for p in ops.inputs:
            base = derived if p.name == "derived" else np.zeros(p.size)
            inputs.append(np.tile(np.asarray(base, float)[:, None], (1, n)))
        u_op = next(op.args[0] for op in ops.ops if op.kind == "output" and op.port == (self.out_port["u"], 0))
        values: list = [None] * len(ops.ops)
        nxt = np.zeros((3, n))
        for k, op in enumerate(ops.ops):
            if op.kind == "input":
                i, e = op.port
                v = inputs[i][e].copy()
            elif op.kind == "const":
                v = np.full(n, float(op.value))
            elif op.kind == "output":
                if op.port[0] == self.out_port["state_next"]:
                    nxt[op.port[1]] = values[op.args[0]]
                continue
            else:
                from kappa.codegen.sx_ops import KIND_BY_NAME

                v = np.asarray(KIND_BY_NAME[op.kind].numpy(*[values[a] for a in op.args]), float).copy()
                v[column[k]] += h
            if k == u_op:
                v = np.full(n, v[0])  # the applied torque is the same for both observers
            values[k] = v
        return {k: (nxt[:, column[k]] - nxt[:, 0]) / h for k in cases}

    def drift_gains(self, program: prog.FixedProgram) -> np.ndarray:
        """Per program node: the ℓ1 gain from a rounding made there at every step to the torque
        over time (0 for nodes that do not reach the stored state but through the torque)."""
        rows = self._drift_rows
        sens = self.state_sensitivities
        gains = np.zeros(len(program.nodes))
        state_nodes = self.state_nodes(program)
        for i, node in enumerate(program.nodes):
            if i in state_nodes and node.kind == "sat":
                gains[i] = self.accumulation_gains[state_nodes.index(i)]
            elif node.kind not in ("const", "in", "state") and node.op in sens:
                gains[i] = float(np.abs(rows @ sens[node.op]).sum()) * (1 + 1e-9)
        return gains

    def rounding_only_state_error(self, program: prog.FixedProgram) -> np.ndarray:
        """Per stored-state element: its one-step arithmetic error at the default tunables with
        the derived constants taken as exact.

        The quantisation of a gain makes the fixed ESO a (very slightly) different observer,
        still stable, so it causes no drift; what an integrator accumulates is the rounding of
        the arithmetic itself, which this isolates.
        """
        d = np.array([self.default_box])
        # the applied torque is the same for the plant and both observers: not an ESO error
        consts = {i for i, n in enumerate(program.nodes) if n.kind == "const"}
        errors = error_bound.propagate(program, self.intervals_of(d), {}, {self.u_node(program)} | consts)
        return np.array([errors.arithmetic_bound(n)[0] for n in self.state_nodes(program)])

    def rounding_only_u_error(self, program: prog.FixedProgram) -> float:
        """The torque's own rounding at the default tunables (derived constants and literals
        exact): the part of the one-step error that does not average out (a slowly moving
        torque keeps the same rounding error for many steps, as a bias would)."""
        d = np.array([self.default_box])
        consts = {i for i, n in enumerate(program.nodes) if n.kind == "const"}
        errors = error_bound.propagate(program, self.intervals_of(d), {}, consts)
        return float(errors.bound(self.u_node(program))[0])

    def local_rounding(self, program: prog.FixedProgram) -> np.ndarray:
        """Per program node: |what its own rounding adds| at the default tunables (operands,
        derived constants and literals exact; a stored state's saturation is not rounding)."""
        d = np.array([self.default_box])
        consts = {i for i, n in enumerate(program.nodes) if n.kind == "const"}
        errors = error_bound.propagate(program, self.intervals_of(d), {}, consts, isolate=True)
        return np.array([float(errors.arithmetic_bound(i)[0]) for i in range(len(program.nodes))])

    def accumulated_u_error(self, analysis: Analysis) -> float:
        """Bound of the persistent torque offset the arithmetic can cause at the defaults: each
        rounding followed along its own path into the stored state and through the ESO's error
        dynamics (ℓ1 gain, `drift_gains`), plus the torque's own rounding."""
        program = analysis.program
        drift = float(self.drift_gains(program) @ self.local_rounding(program))
        return drift + self.rounding_only_u_error(program)

    def scope(self) -> np.ndarray:
        if self.fixed.budget_scope == "all" or self.fixed.range_budget_fraction is not None:
            return np.arange(self.n_boxes)
        if self.fixed.budget_scope != "default":
            raise ValueError(f"budget_scope {self.fixed.budget_scope!r}: 'default' or 'all'")
        return np.array([self.default_box])

    def meets_budget(self, analysis: Analysis) -> tuple[bool, float]:
        """(torque bound and next-step torque error within the budget on the scope, worst)."""
        if not all(c.ok for c in analysis.checks) or not all(c.ok for c in analysis.shifts):
            return False, math.inf
        bound = analysis.errors.bound(self.u_node(analysis.program))
        boxes = np.arange(self.n_boxes) if analysis.boxes is None else np.asarray(analysis.boxes)
        at_default = boxes == self.default_box
        if self.fixed.budget_scope == "default" and at_default.any():
            u = float(np.max(bound[at_default]))
        else:
            u = float(np.max(bound))
        if self.fixed.range_budget_fraction is not None:
            whole = float(np.max(bound)) * self.fixed.u_budget_fraction / self.fixed.range_budget_fraction
            u = max(u, whole)  # the range budget, in the units of the torque budget
        if self.fixed.drift_budget_fraction is None:
            return u <= self.u_budget, u
        drift = self.accumulated_u_error(analysis)
        ok = u <= self.u_budget and drift <= self.u_budget * self.fixed.drift_budget_fraction / self.fixed.u_budget_fraction
        return ok, max(u, drift)

    # ----------------------------------------------------------------- word lengths
    def candidates(self) -> list[int]:
        """Op positions whose result word length is a choice (values, derived, consts)."""
        out = []
        s = self.port["state"]
        for k, op in enumerate(self.step_ops.ops):
            if op.kind == "output":
                continue
            if op.kind == "input" and op.port[0] == s:
                continue
            if op.kind == "input" and op.port[0] != self.port["derived"]:
                continue  # signals: SIGNAL_WORD
            out.append(k)
        return out

    @cached_property
    def chosen(self) -> Analysis:
        """The word-length choice (see the module docstring), analysed over all boxes.

        From all-32-bit, repeatedly narrow to 16 bits the value, or the value with its operands
        or its users (a product is only cheaper when both its operands are narrow), that saves
        the most cycles (CostModel) while the budget holds on the scope. Then fraction lengths
        are moved (`align`) so shifts move whole bytes where the budget allows.
        """
        scope = self.scope()
        self.check_shifts(self.quick_lower(*self.initial_words())[0])  # refuse early, before the search
        words, state_words, _ = self._top_down(None, None, scope)
        words = words | dict(self.fixed.words)
        nearest = self.nearest_roundings(words, state_words, scope)
        drops = self.align(words, state_words, scope, nearest) if self.fixed.align else {}
        analysis = self.analyse(words, state_words, drops=drops, nearest=nearest)
        self.check_shifts(analysis.program)
        return analysis

    def initial_words(self) -> tuple[dict[int, int], tuple[int, ...]]:
        """Where the word-length search starts: every value 32 bits, the signals SIGNAL_WORD."""
        signal_words = {k: SIGNAL_WORD for k, op in enumerate(self.step_ops.ops)
                        if op.kind == "input" and op.port[0] not in (self.port["state"], self.port["derived"])}
        n_state = self.step_ops.inputs[self.port["state"]].size
        return {k: 32 for k in self.candidates()} | signal_words, (32,) * n_state

    @cached_property
    def op_inputs(self) -> list[frozenset]:
        """Per op of the step: the input elements (port, element) its value depends on."""
        out: list[frozenset] = []
        for op in self.step_ops.ops:
            if op.kind == "input":
                out.append(frozenset([op.port]))
            else:
                out.append(frozenset().union(*(out[a] for a in op.args)) if op.args else frozenset())
        return out

    def declared_range_of(self, port: tuple[int, int]) -> tuple[str, float, float, str]:
        """(what, lo, hi, unit) of the declared range an input element of the step comes from."""
        i, e = port
        if i == self.port["derived"]:
            ranges, _ = self.derived_ranges
            name = self.controller.derived_names[e]
            return (f"derived constant {name} (from the spec's parameters and tunables)",
                    float(np.min(ranges[e].lo)), float(np.max(ranges[e].hi)), "")
        key = STATE_RANGES[e] if i == self.port["state"] else SIGNAL_RANGES[self.step_ops.inputs[i].name]
        r = self.spec.ranges[key]
        return f"range {key}", r.min, r.max, r.unit

    def check_shifts(self, program: prog.FixedProgram) -> None:
        """Raise RangeError if a shift of the C would move its container's width or more, naming
        the declared range behind it: of the ranges that reach the shifted value, the one whose
        magnitude is furthest from 1 in octaves (1e30 or 1e-9 next to ranges of a few units
        make formats 100 or 30 bits apart, which no 32-bit container bridges)."""
        bad = [c for c in error_bound.shift_checks(program) if not c.ok]
        if not bad:
            return
        worst = max(bad, key=lambda c: abs(c.bits))
        node = program.nodes[worst.node]
        found = []
        for port in self.op_inputs[node.op] if node.op is not None else ():
            what, lo, hi, unit = self.declared_range_of(port)
            mag = max(abs(lo), abs(hi))
            octaves = abs(math.log2(mag)) if mag > 0 else math.inf
            found.append((octaves, what, lo, hi, unit))
        found = sorted(set(found), reverse=True)
        # the furthest out, and any as far out (within an octave): all of them when all are 1e30
        named = [f"{what} [{lo:.6g}, {hi:.6g}]{' ' + unit if unit else ''}"
                 for octaves, what, lo, hi, unit in found if octaves >= found[0][0] - 1.0]
        culprit = ", ".join(named) if named else "a declared range"
        raise RangeError(
            f"{self.context}: {culprit} cannot be held in fixed point beside the other ranges: node {worst.node}"
            f" ({node.kind}) of the step would shift its {worst.what} by {abs(worst.bits)} bits in a"
            f" {worst.width}-bit container (C leaves a shift by the container's width or more undefined);"
            " declare the range the signal really spans, or use --numeric float")

    def nearest_roundings(self, words: dict, state_words: tuple, scope: np.ndarray) -> frozenset:
        """Ops whose narrowing to 16 bits (a right shift by a byte or more) rounds to nearest.

        A floor is biased by half an LSB, and where a slowly moving value is rounded coarsely
        that bias is a torque offset repeated every step (`accumulated_u_error` counts it).
        Rounding to nearest costs an addition of 2^(s-1) before the shift, so it is used where
        it alone takes at least `FixedOptions.nearest_share` off that drift bound.
        """
        if self.fixed.nearest_share is None:
            return frozenset()
        base = self.analyse(words, state_words, scope)
        if not self.meets_budget(base)[0]:
            return frozenset()
        drift = self.accumulated_u_error(base)
        chosen = set()
        for i, n in enumerate(base.program.nodes):
            report("roundings", i, len(base.program.nodes))
            if n.op is None or n.kind == "sat" or n.fmt.w != 16 or n.post > -8 or n.rounding == "nearest":
                continue
            trial = self.analyse(words, state_words, scope, nearest=frozenset(chosen | {n.op}))
            if self.meets_budget(trial)[0] and self.accumulated_u_error(trial) <= (1 - self.fixed.nearest_share) * drift:
                chosen.add(n.op)
        return frozenset(chosen)

    def _top_down(self, words: dict | None, state_words: tuple | None, scope: np.ndarray):
        cands = self.candidates()
        n_state = self.step_ops.inputs[self.port["state"]].size
        if words is None:
            words, state_words = self.initial_words()
        if self.fixed.greedy:
            current = self.analyse(words, state_words, scope)
            if not self.meets_budget(current)[0]:
                return words, state_words, math.inf
            rejected: set = set()
            while True:
                narrowed = sum(words[k] == 16 for k in cands) + sum(w == 16 for w in state_words)
                report("word lengths", narrowed, len(cands) + n_state)
                options = []
                users: dict[int, set] = {}
                for j, op in enumerate(self.step_ops.ops):
                    for a in op.args:
                        users.setdefault(a, set()).add(j)
                cand_set = set(cands)
                for k in cands:
                    if words[k] != 32:
                        continue
                    groups = {("op", k): {k},
                              ("op+args", k): {k} | {a for a in self.step_ops.ops[k].args
                                                     if a in cand_set and words[a] == 32},
                              ("op+users", k): {k} | {u for u in users.get(k, ()) if u in cand_set and words[u] == 32}}
                    seen = set()
                    for key, group in groups.items():
                        frozen = frozenset(group)
                        if key in rejected or frozen in seen:
                            continue
                        seen.add(frozen)
                        options.append((key, words | {g: 16 for g in group}, state_words))
                for e in range(n_state):
                    if state_words[e] == 32 and ("state", e) not in rejected:
                        sw = tuple(16 if j == e else w for j, w in enumerate(state_words))
                        options.append((("state", e), words, sw))
                # rank by the cycles saved (cheap: lowering only), then try in that order
                ranked = []
                base_cost = self.quick_cost(words, state_words)
                for key, w, sw in options:
                    ranked.append((base_cost - self.quick_cost(w, sw), key, w, sw))
                ranked.sort(key=lambda item: item[0], reverse=True)
                # among the most saving, the one that spends the least of the budget per cycle
                _, base_worst = self.meets_budget(current)
                best = None
                feasible = 0
                for saving, key, w, sw in ranked:
                    if saving <= 0:
                        continue  # may save later, after other values are narrowed
                    if feasible >= self.fixed.search_width:
                        break
                    trial = self.analyse(w, sw, scope)
                    ok, worst = self.meets_budget(trial)
                    if not ok:
                        rejected.add(key)
                        continue
                    feasible += 1
                    score = saving / (max(worst - base_worst, 0.0) + 1e-3 * self.u_budget)
                    if best is None or score > best[0]:
                        best = (score, w, sw, trial)
                if best is None:
                    break
                _, words, state_words, current = best
            return words, state_words, current.cost
        return words, state_words, 0.0

    def align(self, words: dict, state_words: tuple, scope: np.ndarray, nearest: frozenset = frozenset(),
              sweeps: int = 2) -> dict[int, int]:
        """Fraction bits to drop per value (0-7, 0-8 for a 32 x 16 product's wide factor) so that
        shifts move whole bytes.

        Coordinate descent: for each value, the drop that lowers the CostModel cycles most while
        the budget still holds on the scope; two sweeps. The torque and its bounds are left as
        they are (a coarser torque could round past U_max).
        """
        drops: dict[int, int] = {}
        current = self.analyse(words, state_words, scope, drops=drops, nearest=nearest)
        if not self.meets_budget(current)[0]:
            return drops
        keys = [k for k, op in enumerate(self.step_ops.ops)
                if op.kind not in ("output",) and not (op.kind == "input" and op.port[0] == self.port["state"])
                and not (op.kind == "input" and op.port[0] != self.port["derived"])]
        # the torque keeps the format of its bounds, so rounding it can never leave [u_lo, u_hi]
        u_op = next(op.args[0] for op in self.step_ops.ops if op.kind == "output" and op.port == (self.out_port["u"], 0))
        names = self.controller.derived_names
        bound_ops = {k for k, op in enumerate(self.step_ops.ops) if op.kind == "input" and
                     op.port[0] == self.port["derived"] and names[op.port[1]] in ("u_lo", "u_hi")}
        keys = [k for k in keys if k != u_op and k not in bound_ops]
        # the 32-bit factor of a 32 x 16 product may also drop a whole byte: it then fits 24 bits,
        # and the product is two MULs shorter (prog.operand_bits)
        p = current.program
        wide_factors = {p.nodes[n.args[0]].op for n in p.nodes if n.kind == "mul" and n.prim == "m32x16"}
        for sweep in range(sweeps):
            changed = False
            for j, k in enumerate(keys):
                report(f"byte alignment (sweep {sweep + 1} of at most {sweeps})", j, len(keys))
                options = []
                for dbits in range(9 if k in wide_factors else 8):
                    if dbits == drops.get(k, 0):
                        continue
                    trial = drops | {k: dbits}
                    options.append((self.quick_cost(words, state_words, trial, nearest), dbits, trial))
                options.sort(key=lambda o: o[0])
                for cost, dbits, trial in options:
                    if cost >= current.cost:
                        break
                    a = self.analyse(words, state_words, scope, drops=trial, nearest=nearest)
                    if self.meets_budget(a)[0]:
                        drops, current, changed = trial, a, True
                        break
            if not changed:
                break
        return drops
