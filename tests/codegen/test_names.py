"""The controller's names reach the op list and the generated C, and change nothing else.

codegen.controller marks its key quantities (innovation, eta / b, u_unc, the clamp's stages, the
next ESO state, ...) on the SX graph (codegen.sx_ops.Names); `from_function` turns the marks into
`Op.name`. The tests check that the marked Function computes exactly what the plain one does, in
the same order, that each name sits on the op that computes that quantity, and that the C takes
the name instead of a numbered temporary.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from kappa.codegen import float_c, generate as gen, observer, sx_ops
from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.specs import load_spec

VARIANTS = [ControllerOptions(d, m, v, lim) for d in observer.DISCRETISATIONS for m in (False, True)
            for v in ("observer", "gyro") for lim in (0.05, None)]


def _plain(ops: sx_ops.OpList) -> list:
    return [replace(op, name=None) for op in ops.simplify().ops]


@pytest.mark.parametrize("spec_name", ["lever_arm", "damped_pendulum"])
def test_the_named_step_is_the_step_op_for_op(spec_name):
    """Every option set of both specs: the step with its names marked, names dropped, is the
    plain step's op list (same ops, same operands, same order), with the same outputs."""
    spec = load_spec(spec_name)
    for options in VARIANTS:
        controller = Controller(spec, options)
        plain = sx_ops.from_function(controller.step)
        named = sx_ops.from_function(controller.named_step())
        assert named.outputs == plain.outputs and named.zeros == plain.zeros, options.label
        assert _plain(named) == _plain(plain), options.label
        assert named.simplify().named(), options.label


def _by_name(ops: sx_ops.OpList) -> dict[str, int]:
    return {op.name: k for k, op in enumerate(ops.ops) if op.name}


def _input(ops: sx_ops.OpList, k: int) -> tuple[str, int] | None:
    op = ops.ops[k]
    return (ops.inputs[op.port[0]].name, op.port[1]) if op.kind == "input" else None


def _output_op(ops: sx_ops.OpList, name: str, e: int = 0) -> int:
    o = ops.output_index(name)
    return next(op.args[0] for op in ops.ops if op.kind == "output" and op.port == (o, e))


@pytest.mark.parametrize("spec_name", ["lever_arm", "damped_pendulum"])
def test_names_sit_on_the_ops_that_compute_those_quantities(spec_name):
    """In the op list the float back end emits (prepared): the innovation is y - xh1 of the
    stored state, the tracking error y - r, the clamp's two stages an fmax then an fmin, the
    outputs u, u_unc and the next state come from the ops named u_constrained, u_unc and
    x1_next / x2_next; the value eta / b the law adds is the third estimate (plain law)."""
    spec = load_spec(spec_name)
    ops = float_c.prepare(sx_ops.from_function(gen.emitted_functions(spec).step))
    k = _by_name(ops)
    innovation = ops.ops[k["innovation"]]
    assert innovation.kind == "sub" and [_input(ops, a) for a in innovation.args] == [("y", 0), ("state", 0)]
    tracking = ops.ops[k["tracking_error"]]
    assert tracking.kind == "sub" and [_input(ops, a) for a in tracking.args] == [("y", 0), ("r", 0)]
    above, limited = ops.ops[k["innovation_above_lo"]], ops.ops[k["innovation_limited"]]
    assert above.kind == "fmax" and k["innovation"] in above.args
    assert limited.kind == "fmin" and k["innovation_above_lo"] in limited.args
    assert _output_op(ops, "u") == k["u_constrained"] and ops.ops[k["u_constrained"]].kind == "fmin"
    assert _output_op(ops, "u_unc") == k["u_unc"] and ops.ops[k["u_unc"]].kind == "neg"
    assert ops.ops[k["u_unc"]].args == (k["minus_u_unc"],)
    assert [_output_op(ops, "state_next", e) for e in range(2)] == [k["x1_next"], k["x2_next"]]
    assert _output_op(ops, "estimate", 2) == k["eta_over_b"]
    assert k["eta_over_b"] in ops.ops[k["feedback_with_eta"]].args
    names = [op.name for op in ops.ops if op.name]
    assert len(names) == len(set(names))


def test_named_values_are_the_quantities_numerically():
    """The values of named ops, evaluated by the op list, against the same quantities computed
    here from the inputs (float64): innovation, tracking error, u_unc and eta / b."""
    spec = load_spec()
    fns = gen.emitted_functions(spec)
    ops = sx_ops.from_function(fns.step).simplify()
    k = _by_name(ops)
    wanted = ["innovation", "tracking_error", "u_unc", "eta_over_b", "u_weighted"]
    # each named value as one more output of the same ops
    extra = tuple(sx_ops.Port(f"q_{n}", 1) for n in wanted)
    outs = tuple(sx_ops.Op("output", (k[n],), port=(len(ops.outputs) + j, 0)) for j, n in enumerate(wanted))
    probe = replace(ops, outputs=ops.outputs + extra, ops=ops.ops + outs)
    rng = np.random.default_rng(3)
    n = 50
    state = rng.uniform(-0.5, 0.5, (3, n))
    y, gyro, r, rd, rdd = rng.uniform(-0.5, 0.5, (5, n))
    derived = fns.controller.derived_values()
    c = dict(zip(fns.controller.derived_names, derived))
    values = probe.evaluate(state, y[None], gyro[None], r[None], rd[None], rdd[None],
                            np.repeat(derived[:, None], n, axis=1))
    got = dict(zip(wanted, (v[0] for v in values[len(ops.outputs):])))
    innovation = y - state[0]
    np.testing.assert_allclose(got["innovation"], innovation, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got["tracking_error"], y - r, rtol=0, atol=1e-15)
    e = np.clip(innovation, -0.05, 0.05)
    x2, eta = state[1] + c["obs_lc2"] * e, state[2] + c["obs_lc3_over_b"] * e
    u_unc = -(c["law_k_e"] * (y - r) + c["law_k_v"] * (x2 - rd) + eta - c["law_k_a"] * rdd)
    np.testing.assert_allclose(got["eta_over_b"], eta, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(got["u_unc"], u_unc, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got["u_weighted"], c["law_kappa_w"] * u_unc, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("spec_name", ["lever_arm", "damped_pendulum"])
def test_the_generated_step_declares_the_names_and_no_numbered_temporary(spec_name):
    """kappa_step of the default options declares every value under a controller name: the
    names of the op list are its locals, none of them t<number>."""
    spec = load_spec(spec_name)
    source = gen.render(spec)["kappa_controller.c"]
    start = source.index("float kappa_step(kappa_state_t *s")
    step = source[start:source.index("\n}\n", start)]
    declared = re.findall(r"const (?:float|bool) (\w+) = ", step)
    ops = float_c.prepare(sx_ops.from_function(gen.emitted_functions(spec).step))
    local = [op.name for op in ops.ops if op.kind not in ("input", "const", "output")]
    assert None not in local
    assert set(local) <= set(declared)
    assert not [d for d in declared if re.fullmatch(r"t\d+", d)]


def test_reserved_and_repeated_names_get_a_suffix():
    """A name already in scope (the step's u, the setter's d) or given twice is never declared
    twice: the emitter suffixes it and the C still compiles as one value each."""
    ops = sx_ops.OpList(
        "f", (sx_ops.Port("x", 1),), (sx_ops.Port("out", 2),),
        (sx_ops.Op("input", port=(0, 0)), sx_ops.Op("neg", (0,), name="u"), sx_ops.Op("sq", (1,), name="u"),
         sx_ops.Op("output", (1,), port=(0, 0)), sx_ops.Op("output", (2,), port=(0, 1))))
    lines = float_c.emit(ops, {(0, 0): "x"}, {(0, 0): "o[0]", (0, 1): "o[1]"}, reserved=("u",)).lines
    assert lines == ("const float u_2 = -x;", "o[0] = u_2;", "const float u_3 = u_2 * u_2;", "o[1] = u_3;")


def test_the_reduction_factor_names_its_quantities_in_both_back_ends():
    """kappa_reduction_factor (eq. 22): the named Function is the plain expression op for op,
    its named values are what their names say (checked against numpy at u_unc on both sides of
    the zero threshold), and both back ends' C declare them instead of numbered temporaries."""
    import casadi as ca

    from kappa.codegen import control_law
    from kappa.codegen.fixed.backend import cached_build

    spec = load_spec()
    controller = Controller(spec)
    named_fn = controller.reduction_factor_function
    u, u_unc = ca.SX.sym("u"), ca.SX.sym("u_unc")
    derived = ca.SX.sym("derived", len(controller.derived_names))
    kappa_w = derived[controller.derived_names.index("law_kappa_w")]
    plain_fn = ca.Function("k", [u, u_unc, derived], [control_law.reduction_factor(u, u_unc, kappa_w)])
    named = sx_ops.from_function(named_fn)
    assert _plain(named) == _plain(sx_ops.from_function(plain_fn))
    d = controller.derived_values()
    for uu, uc in ((0.3, 0.6), (-0.2, -0.25), (0.0, 0.0), (0.1, 1e-12)):
        got = dict(zip([named_fn.name_out(i) for i in range(named_fn.n_out())],
                       (float(v) for v in named_fn(uu, uc, d))))
        nonzero = abs(uc) > control_law.KAPPA_ZERO_TORQUE
        safe = uc if nonzero else 1.0
        assert got[sx_ops.NAME_PREFIX + "u_unc_magnitude"] == abs(uc)
        assert got[sx_ops.NAME_PREFIX + "u_unc_nonzero"] == float(nonzero)
        assert got[sx_ops.NAME_PREFIX + "u_unc_safe"] == safe
        assert got[sx_ops.NAME_PREFIX + "kappa_ratio"] == uu / safe
        assert got["kappa"] == (uu / safe if nonzero else d[controller.derived_names.index("law_kappa_w")])
    for source in (gen.render(spec)["kappa_controller.c"], cached_build(spec).files["kappa_controller_fixed.c"]):
        start = source.index("float kappa_reduction_factor(float u, float u_unc")
        body = source[start:source.index("\n}\n", start)]
        declared = re.findall(r"const (?:float|bool) (\w+) = ", body)
        assert {"u_unc_magnitude", "u_unc_nonzero", "u_unc_safe", "kappa_ratio"} <= set(declared)
