"""The real-valued spec (float64 CasADi Function) vs the fixed-point C: inside the proven bound.

For every tested point (tunables anywhere in their declared range, the stored ESO state anywhere
in its box, every input anywhere in its declared range; the box corners included) the fixed C's
torque, unconstrained torque, estimate and next ESO state differ from the float64 spec by no
more than what codegen.fixed proved for the tunable sub-box the point lies in. The bound is also
required to be useful: at most 1 % of the torque limit at the lever arm's defaults.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from kappa.codegen.fixed import error_bound, int_model
from kappa.codegen.fixed.backend import SIGNALS, saturation_box
from kappa.codegen.fixed.backend import cached_build
from kappa.host.sil import FixedLibrary
from support.fixed import random_cases, random_tunables, real_outputs, scales, signal_scales, state_scales

COLUMNS = ("u", "u_unc", "xh1", "xh2", "xh3", "x1", "x2", "x3")


@pytest.fixture(scope="module")
def setup(spec):
    build = cached_build(spec)
    return build, FixedLibrary(build), build.design, output_bounds(build.design)


def output_bounds(design) -> np.ndarray:
    """The proven bound of each COLUMNS output, per tunable box: (boxes, 8)."""
    program = design.chosen.program
    ou = design.out_port
    nodes = [program.outputs[(ou["u"], 0)], program.outputs[(ou["u_unc"], 0)]] + \
        [program.outputs[(ou["estimate"], e)] for e in range(3)] + design.state_nodes(program)
    return np.stack([design.chosen.errors.bound(n) for n in nodes], axis=1)


def _check(setup, tunables: np.ndarray, states: np.ndarray, inputs: np.ndarray) -> float:
    """Assert every column inside its bound; return the largest |du| / bound."""
    build, lib, design, bounds = setup
    names = design.controller.tunable_names
    derived = lib.derived_of(tunables)
    fixed = lib.batch(states, inputs, derived) * scales(build)
    real = real_outputs(build, tunables, states * state_scales(build), inputs * signal_scales(build))
    worst = 0.0
    for k in range(len(states)):
        box = design.box_index(dict(zip(names, tunables[k])))
        err = np.abs(fixed[k] - real[k])
        slack = bounds[box] * (1 + 1e-9) + 1e-12 * np.abs(real[k])  # float64 reference rounding
        bad = [COLUMNS[c] for c in range(8) if not err[c] <= slack[c]]
        assert not bad, (f"outside the proven bound in box {box}: {bad}; errors {err.tolist()}, "
                         f"bounds {bounds[box].tolist()}, tunables {tunables[k].tolist()}, "
                         f"state {states[k].tolist()}, inputs {inputs[k].tolist()}")
        worst = max(worst, err[0] / bounds[box][0])
    return worst


def test_random_points_and_box_corners_are_inside_the_bound(setup):
    build, _, design, _ = setup
    rng = np.random.default_rng(77)
    tunables = random_tunables(design, 64, rng)
    states, inputs = random_cases(build, 64 * 40, rng, corner_fraction=0.5)
    which = np.repeat(np.arange(64), 40)
    worst = _check(setup, tunables[which], states, inputs)
    assert worst > 0.05, "the bound is far above every observed error: suspiciously loose"


def _tunable_strategy(spec, name):
    t = spec.tunable(name)
    return st.floats(min_value=float(np.float32(t.min)), max_value=float(np.float32(t.max)), width=32)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
@example(data=None)
def test_hypothesis_points_are_inside_the_bound(setup, data):
    build, _, design, _ = setup
    spec = design.spec
    names = design.controller.tunable_names
    row = np.array([float(np.float32(spec.tunable(n).default)) for n in names])
    program = design.chosen.program
    state = np.zeros((1, 3), dtype=np.int64)
    inputs = np.zeros((1, 5), dtype=np.int64)
    sig = build.context["signals"]
    if data is None:  # the corner the bound is tightest at: smallest h and eps, largest Ts
        for n, v in (("prediction_time", spec.tunable("prediction_time").min),
                     ("observer_eps", spec.tunable("observer_eps").min),
                     ("sample_time", spec.tunable("sample_time").max)):
            row[names.index(n)] = float(np.float32(v))
        for e, f in enumerate(program.state_formats):
            state[0, e] = math.floor(design.state_ranges[e][1] * 2.0**f.f)
        for j, s in enumerate(sig):
            inputs[0, j] = s["lo_q"]
    else:
        for n in design.tunable_dims:
            row[names.index(n)] = data.draw(_tunable_strategy(spec, n), label=n)
        for e, f in enumerate(program.state_formats):
            lo, hi = design.state_ranges[e]
            state[0, e] = data.draw(st.integers(math.ceil(lo * 2.0**f.f), math.floor(hi * 2.0**f.f)), label=f"x{e + 1}")
        for j, s in enumerate(sig):
            inputs[0, j] = data.draw(st.integers(s["lo_q"], s["hi_q"]), label=s["name"])
    _check(setup, row.reshape(1, -1), state, inputs)


def test_the_bound_is_useful_at_the_lever_arm_defaults(setup):
    build, _, design, _ = setup
    report = build.report
    limit = design.spec.tunable("torque_limit").max
    assert report["bounds"]["u"]["default"] <= 0.01 * limit
    assert report["bounds"]["u_drift_from_state_rounding"]["default"] <= 0.01 * limit
    # and it is what the analysis of the default point box says
    analysis = design.chosen
    assert analysis.errors.bound(design.u_node(analysis.program))[design.default_box] <= 0.01 * limit


def test_drift_follows_each_rounding_along_its_own_path(setup):
    """The innovation y - x1 reaches the stored state through the current estimator's gains and
    the prediction (closed form below), not as three independent state errors; so following
    each rounding's path can only tighten the lumped bound (triangle inequality)."""
    build, _, design, _ = setup
    names = design.controller.derived_names
    c = dict(zip(names, design.controller.derived_values()))
    ops = design.step_ops
    innovation = next(k for k, op in enumerate(ops.ops) if op.kind == "sub" and
                      {ops.ops[a].kind for a in op.args} == {"input"} and
                      any(ops.ops[a].port == (design.port["state"], 0) for a in op.args))
    j3 = c["obs_lc3_over_b"]
    j2 = c["obs_lc2"] + c["obs_ts_b"] * j3          # x2' = xh2 + Ts b (d + u), u held
    j1 = c["obs_lc1"] + c["obs_half_ts"] * (c["obs_lc2"] + j2)
    np.testing.assert_allclose(design.state_sensitivities[innovation], [j1, j2, j3], rtol=1e-6)
    # the l1 gain of the torque to that injection, against the sum of its per-state gains
    rows = design._drift_rows
    path_gain = np.abs(rows @ np.array([j1, j2, j3])).sum()
    assert path_gain <= design.accumulation_gains @ np.abs([j1, j2, j3])
    program = build.design.chosen.program
    lumped = design.accumulation_gains @ design.rounding_only_state_error(program) + \
        design.rounding_only_u_error(program)
    assert design.accumulated_u_error(design.chosen) <= lumped * (1 + 1e-9)


def test_the_velocity_error_rounds_to_nearest_where_its_floor_is_the_largest_drift(setup):
    """rd - xh2, narrowed from 32 bits to Q6.9, is the one value the design rounds to nearest
    besides the torque (FixedDesign.nearest_roundings): its floor alone is more than a quarter
    of the drift bound (the rule's share; checked here without the byte alignment, where the
    rule looks). Its integer is the operands' exact difference rounded to nearest (|error| <=
    half an LSB, against the same difference from the operands' own integers; a floor would be
    off by up to one LSB and half an LSB on average), and the error analysis counts half an LSB
    for it."""
    build, lib, design, _ = setup
    a = design.chosen
    program = a.program
    nearest = [i for i, n in enumerate(program.nodes) if n.op in a.nearest]
    assert len(nearest) == 1
    i = nearest[0]
    n = program.nodes[i]
    assert (n.kind, n.fmt.w, n.work, n.post, n.rounding) == ("sub", 16, 32, -16, "nearest")
    assert {program.nodes[j].kind for j in n.args} == {"in", "add"}   # rd, and xh2 = x2 + lc2 e
    floor, rounded = (design.analyse(a.words, a.state_words, design.scope(), nearest=x)
                      for x in (a.nearest - {n.op}, a.nearest))
    assert design.accumulated_u_error(rounded) <= (1 - design.fixed.nearest_share) * design.accumulated_u_error(floor)
    assert design.local_rounding(program)[i] == pytest.approx(0.5 * n.fmt.lsb, rel=1e-6)
    rng = np.random.default_rng(8)
    states, inputs = random_cases(build, 4000, rng, corner_fraction=0.2)
    derived = lib.derived_of(random_tunables(design, 1, rng))[0]
    feed = {(design.port["state"], e): states[:, e] for e in range(3)}
    feed.update({(design.port[s], 0): inputs[:, j] for j, s in enumerate(SIGNALS)})
    feed.update({(design.port["derived"], e): np.full(len(states), derived[e]) for e in range(len(derived))})
    _, values = int_model.run(program, {k: v for k, v in feed.items() if k in program.input_formats})
    x, y = (values[j].astype(float) * 2.0 ** n.align[k] for k, j in enumerate(n.args))
    exact = (x - y) * 2.0 ** n.post
    error = values[i] - exact
    assert np.all(np.abs(error) <= 0.5) and abs(np.mean(error)) < 0.05


def test_no_overflow_is_proved_over_the_whole_box(setup):
    build, _, design, _ = setup
    checks = design.chosen.checks
    assert checks and all(c.ok for c in checks), [c for c in checks if not c.ok][:3]
    assert build.report["overflow"]["proved"]
    assert build.report["overflow"]["containers_checked"] == len(checks)


def test_every_value_lies_in_its_proven_interval(setup):
    """error_bound.value_intervals (what the formats and the overflow proof use; a clamp's
    interval is its bounds', tighter than real + error) holds every node's integer value at
    random points and box corners, each in its own tunable box."""
    build, lib, design, _ = setup
    program = design.chosen.program
    rng = np.random.default_rng(21)
    tunables = random_tunables(design, 32, rng)
    states, inputs = random_cases(build, 32 * 60, rng, corner_fraction=0.5)
    which = np.repeat(np.arange(32), 60)
    derived = lib.derived_of(tunables)[which]
    feed = {(design.port["state"], e): states[:, e] for e in range(3)}
    feed.update({(design.port[n], 0): inputs[:, j] for j, n in enumerate(SIGNALS)})
    feed.update({(design.port["derived"], e): derived[:, e] for e in range(derived.shape[1])})
    _, values = int_model.run(program, {k: v for k, v in feed.items() if k in program.input_formats})
    names = design.controller.tunable_names
    boxes = np.array([design.box_index(dict(zip(names, t))) for t in tunables])[which]
    intervals = error_bound.value_intervals(program, design.chosen.errors)
    clamp = [i for i, n in enumerate(program.nodes) if n.kind in ("fmin", "fmax")]
    assert clamp
    for i, n in enumerate(program.nodes):
        v = values[i] * 2.0 ** -n.fmt.f
        lo, hi = (np.broadcast_to(x, (design.n_boxes,))[boxes] for x in intervals[i])
        assert np.all(v >= lo - 1e-12) and np.all(v <= hi + 1e-12), (i, n.kind)
    u = program.outputs[(design.out_port["u"], 0)]
    real_plus_error = np.max(np.abs(design.chosen.errors.real[u].hi + design.chosen.errors.hi[u]))
    assert np.max(np.abs(intervals[u][1])) < real_plus_error   # the clamp's interval is the tighter


def test_state_bound_splits_arithmetic_and_saturation(setup):
    """Where the real next state stays in the box the state saturates to, only the arithmetic part
    of its bound applies."""
    build, lib, design, _ = setup
    analysis = design.chosen
    rng = np.random.default_rng(9)
    tunables = random_tunables(design, 1, rng)  # the defaults
    states, inputs = random_cases(build, 4000, rng, corner_fraction=0.0)
    derived = lib.derived_of(tunables)
    fixed = lib.batch(states, inputs, derived) * scales(build)
    real = real_outputs(build, np.repeat(tunables, len(states), axis=0), states * state_scales(build),
                        inputs * signal_scales(build))
    for e, node in enumerate(design.state_nodes(analysis.program)):
        # the box the stored state saturates to (inside the state box: program.aligned_saturation)
        f = analysis.program.state_formats[e].f
        lo, hi = (q * 2.0**-f for q in saturation_box(design, analysis.program, e))
        inside = (real[:, 5 + e] >= lo) & (real[:, 5 + e] <= hi)
        arithmetic = analysis.errors.arithmetic_bound(node)[design.default_box]
        assert inside.any()
        assert np.all(np.abs(fixed[inside, 5 + e] - real[inside, 5 + e]) <= arithmetic * (1 + 1e-9) + 1e-12)
        # outside, the stored value is the box's edge (saturated), never beyond it
        assert np.all(fixed[:, 5 + e] >= lo - 1e-12) and np.all(fixed[:, 5 + e] <= hi + 1e-12)


def test_torque_never_leaves_the_input_bounds(setup):
    build, lib, design, _ = setup
    rng = np.random.default_rng(4)
    tunables = random_tunables(design, 40, rng)
    derived = lib.derived_of(tunables)
    states, inputs = random_cases(build, 40 * 200, rng, corner_fraction=0.5)
    u = lib.batch(states, inputs, derived[np.repeat(np.arange(40), 200)])[:, 0] * scales(build)[0]
    lo, hi = design.spec.input_bounds
    assert np.all(u >= lo) and np.all(u <= hi)


@pytest.mark.parametrize("spec_name", ["lever_arm", "damped_pendulum"])
def test_tables_of_model_assisted_laws_stay_inside_the_bound(spec_name):
    """cos (lever arm) and sin + tanh (pendulum) tables in the law: all-32-bit quick designs."""
    from kappa.codegen.controller import ControllerOptions
    from kappa.codegen.fixed.design import FixedOptions
    from kappa.codegen.specs import load_spec

    spec = load_spec(spec_name)
    fixed = FixedOptions(greedy=False, align=False, splits={"prediction_time": 3, "observer_eps": 3,
                                                           "sample_time": 3, "control_weight": 2})
    build = cached_build(spec, ControllerOptions(model_assisted=True), fixed)
    lib = FixedLibrary(build)
    design = build.design
    assert {"cos", "sin", "tanh"} & {n.kind for n in design.chosen.program.nodes}
    bounds = output_bounds(design)
    rng = np.random.default_rng(13)
    tunables = random_tunables(design, 24, rng)
    states, inputs = random_cases(build, 24 * 200, rng, corner_fraction=0.3)
    which = np.repeat(np.arange(24), 200)
    fixed_out = lib.batch(states, inputs, lib.derived_of(tunables)[which]) * scales(build)
    real = real_outputs(build, tunables[which], states * state_scales(build), inputs * signal_scales(build))
    names = design.controller.tunable_names
    box = np.array([design.box_index(dict(zip(names, t))) for t in tunables])[which]
    assert np.all(np.abs(fixed_out - real) <= bounds[box] * (1 + 1e-9) + 1e-12 * np.abs(real))
