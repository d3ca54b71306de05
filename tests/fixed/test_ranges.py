"""Range analysis (codegen.fixed.ranges): sound intervals, subdivision, and the refusals."""

import dataclasses
import math
import re

import casadi as ca
import numpy as np
import pytest

from kappa.codegen import model_check
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed import error_bound
from kappa.codegen.fixed.backend import render_fixed
from kappa.codegen.fixed.design import FixedDesign, FixedOptions
from kappa.codegen.fixed.ranges import (Box, RangeError, bisect_range, evaluate_intervals, point_values,
                                  tunable_partition)
from kappa.codegen.spec import PhysicalParameter, PlantSpec, SignalRange, standard_tunables
from kappa.codegen.sx_ops import expression_ops, from_function


def _ops(expr_of, n=2):
    xs = [ca.SX.sym(f"x{i}") for i in range(n)]
    fn = ca.Function("f", xs, [expr_of(*xs)], [f"x{i}" for i in range(n)], ["f"], {"live_variables": False})
    return from_function(fn)


CASES = {
    "poly": (lambda a, b: a * b - a * a + 3 * b, [(-2, 3), (-1, 4)]),
    "sin_cos": (lambda a, b: ca.sin(a) * ca.cos(b) + ca.sin(a + b), [(-4, 1), (0.5, 7)]),
    "div": (lambda a, b: a / b + 1 / (b * b), [(-3, 2), (0.5, 2)]),
    "tanh_exp": (lambda a, b: ca.tanh(5 * a) + ca.exp(b / 3), [(-1, 1), (-2, 3)]),
    "minmax_abs": (lambda a, b: ca.fmin(ca.fmax(a, -0.5), b) + ca.fabs(a - b), [(-2, 2), (-1, 1)]),
    "sqrt_log": (lambda a, b: ca.sqrt(a) + ca.log(b), [(0, 4), (0.1, 10)]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_intervals_contain_every_sampled_value(name):
    fn, box = CASES[name]
    ops = _ops(fn)
    rng = np.random.default_rng(0)
    k = 200  # sub-boxes
    lo = [rng.uniform(a, b, k) for a, b in box]
    hi = [np.minimum(l + rng.uniform(0, (b - a) / 3, k), b) for l, (a, b) in zip(lo, box)]
    iv = evaluate_intervals(ops, {(i, 0): (lo[i], hi[i]) for i in range(2)})
    out = next(op.args[0] for op in ops.ops if op.kind == "output")
    for _ in range(20):
        pts = {(i, 0): lo[i] + rng.uniform(0, 1, k) * (hi[i] - lo[i]) for i in range(2)}
        corners = {(i, 0): np.where(rng.integers(0, 2, k) == 1, hi[i], lo[i]) for i in range(2)}
        for p in (pts, corners):
            v = point_values(ops, p)[out]
            assert np.all(iv[out].lo <= v) and np.all(v <= iv[out].hi), name


def test_sin_interval_is_exact_at_its_extrema():
    ops = _ops(lambda a: ca.sin(a), 1)
    iv = evaluate_intervals(ops, {(0, 0): (np.array([1.0, -0.1, 3.0]), np.array([2.0, 0.1, 3.5]))})
    out = next(op.args[0] for op in ops.ops if op.kind == "output")
    assert iv[out].hi[0] == 1.0 and iv[out].lo[0] == pytest.approx(math.sin(1.0), abs=1e-12)
    assert iv[out].lo[1] == pytest.approx(-math.sin(0.1), abs=1e-12)
    assert iv[out].hi[2] == pytest.approx(math.sin(3.0), abs=1e-12)


def test_subdivision_tightens_the_observer_gain_where_intervals_blow_up():
    """lc3 = (1 - exp(-Ts/eps))^3 / Ts^2: Ts twice; one box is 100x too wide, bisection is tight."""
    ts, eps = ca.SX.sym("ts"), ca.SX.sym("eps")
    beta = ca.exp(-ts / eps)
    ops = expression_ops((1 - beta) ** 3 / ts**2, [ts, eps], "lc3")
    out = next(op.args[0] for op in ops.ops if op.kind == "output")
    bounds = {"ts": (0.001, 0.02), "eps": (0.005, 0.5)}
    plain = evaluate_intervals(ops, {(0, 0): bounds["ts"], (1, 0): bounds["eps"]})[out].hi[0]

    def iv(box):
        r = evaluate_intervals(ops, {(0, 0): (box.lo["ts"], box.hi["ts"]), (1, 0): (box.lo["eps"], box.hi["eps"])})
        return r[out].lo, r[out].hi

    def pts(p):
        return point_values(ops, {(0, 0): p["ts"], (1, 0): p["eps"]})[out]

    lo, hi = bisect_range(iv, pts, Box.of(bounds), ["ts", "eps"], rel_tol=1e-3)
    grid = np.meshgrid(np.geomspace(0.001, 0.02, 400), np.geomspace(0.005, 0.5, 400))
    sampled = pts({"ts": grid[0].ravel(), "eps": grid[1].ravel()}).max()
    assert sampled <= hi <= sampled * 1.01
    assert plain > 50 * hi


def test_partition_covers_the_tunable_box():
    box = tunable_partition({"h": (0.02, 1.0), "w": (0.0, 10.0)}, {"h": 5, "w": 3})
    assert box.size == 15
    assert box.lo["h"].min() == 0.02 and box.hi["h"].max() == 1.0
    assert box.lo["w"].min() == 0.0 and box.hi["w"].max() == 10.0
    rng = np.random.default_rng(1)
    for h, w in zip(np.exp(rng.uniform(np.log(0.02), 0, 500)), rng.uniform(0, 10, 500)):
        assert np.any((box.lo["h"] <= h) & (h <= box.hi["h"]) & (box.lo["w"] <= w) & (w <= box.hi["w"]))


def test_derived_ranges_contain_the_derived_constants_of_sampled_tunables(spec):
    design = FixedDesign(spec, fixed=FixedOptions(splits={"prediction_time": 3, "observer_eps": 3,
                                                          "sample_time": 3, "control_weight": 2}))
    ranges, _ = design.derived_ranges
    rng = np.random.default_rng(3)
    names = design.controller.tunable_names
    for _ in range(300):
        values = {n: spec.tunable(n).default for n in names}
        for n in design.tunable_dims:
            t = spec.tunable(n)
            values[n] = float(np.exp(rng.uniform(np.log(t.min), np.log(t.max)))) if t.min > 0 else rng.uniform(t.min, t.max)
        box = design.box_index(values)
        d = design.controller.derived_values(values)
        for e, v in enumerate(d):
            assert ranges[e].lo[box] <= v <= ranges[e].hi[box], (design.controller.derived_names[e], v)


# --------------------------------------------------------------------------- refusals
def _spec_with_drift(build_drift, name="bad_arm"):
    theta, omega, tau = ca.SX.sym("theta"), ca.SX.sym("omega"), ca.SX.sym("tau")
    inertia = PhysicalParameter("I", 0.0233, "kg m^2")
    k = PhysicalParameter("k", 0.01, "N m rad")
    return PlantSpec(
        name=name, doc="a plant whose model the analysis cannot bound",
        position=theta, velocity=omega, torque=tau,
        ode=(omega, (tau + build_drift(theta, k.symbol)) / inertia.symbol),
        physical=(inertia, k), input_bounds=(-0.98, 0.98),
        ranges={"position": SignalRange("position", -math.pi, math.pi, "rad"),
                "velocity": SignalRange("velocity", -20.0, 20.0, "rad/s"),
                "acceleration": SignalRange("acceleration", -100.0, 100.0, "rad/s^2"),
                "eta": SignalRange("eta", -100.0, 100.0, "rad/s^2")},
        tunables=standard_tunables(torque_limit=0.98),
    ).validate()


def test_division_by_a_range_containing_zero_is_refused_naming_the_node(monkeypatch):
    # the controller's sampled check (codegen.model_check) would refuse first; this is the analysis's own
    monkeypatch.setattr(model_check, "check_nominal_drift", lambda spec: None)
    spec = _spec_with_drift(lambda theta, k: k / theta)  # f_nom = k / (I theta): theta can be 0
    with pytest.raises(RangeError, match=r"node \d+ \(.*\).*divisor of node \d+ \(div\).*contains 0: "
                                         r"\[-3\.14159, 3\.14159\]"):
        render_fixed(spec, ControllerOptions(model_assisted=True))


def test_a_pole_in_a_range_is_refused_naming_the_node(monkeypatch):
    monkeypatch.setattr(model_check, "check_nominal_drift", lambda spec: None)
    spec = _spec_with_drift(lambda theta, k: k * ca.tan(theta))
    with pytest.raises(RangeError, match=r"node \d+ \(input\) = theta is the argument of node \d+ \(tan\) and "
                                         r"contains a pole: range \[-3\.14159, 3\.14159\]"):
        render_fixed(spec, ControllerOptions(model_assisted=True))


def test_an_unbounded_input_is_refused_naming_it():
    ops = _ops(lambda a, b: a + b)
    with pytest.raises(RangeError, match=r"node \d+ \(input\) = x1 is an unbounded input: range \[-inf, inf\]"):
        evaluate_intervals(ops, {(0, 0): (0.0, 1.0), (1, 0): (-math.inf, math.inf)})


def test_an_input_without_a_declared_range_is_refused():
    ops = _ops(lambda a, b: a * b)
    with pytest.raises(RangeError, match="x1 has no declared range"):
        evaluate_intervals(ops, {(0, 0): (0.0, 1.0)})


def test_a_spec_with_an_infinite_range_is_refused_before_the_analysis(spec):
    bad = dataclasses.replace(spec, ranges={**spec.ranges,
                                            "velocity": SignalRange("velocity", -math.inf, math.inf, "rad/s")})
    with pytest.raises(ValueError, match="velocity"):
        render_fixed(bad)


# --------------------------------------------------------------------------- ranges no container holds
def _scaled(spec, magnitude: float, *names: str) -> PlantSpec:
    ranges = dict(spec.ranges)
    for n in names:
        ranges[n] = SignalRange(n, -magnitude, magnitude, spec.ranges[n].unit)
    return dataclasses.replace(spec, ranges=ranges)


ALL_RANGES = ("position", "velocity", "acceleration", "eta")


@pytest.mark.parametrize("magnitude, names, named", [
    (1e30, ALL_RANGES, ALL_RANGES),            # the attack of #25: exit 0, x >> 105 on an int32 before
    (1e30, ("velocity",), ("velocity",)),
    (1e-9, ("acceleration",), ("acceleration",)),  # x >> 38 on an int32 before
], ids=["all at 1e30", "velocity at 1e30", "acceleration at 1e-9"])
def test_ranges_that_need_shifts_beyond_the_container_are_refused_naming_them(spec, magnitude, names, named):
    bad = _scaled(spec, magnitude, *names)
    coarse = FixedOptions(splits={"prediction_time": 2, "observer_eps": 2, "sample_time": 2})  # quicker ranges
    with pytest.raises(RangeError) as info:
        FixedDesign(bad, fixed=coarse).chosen
    text = str(info.value)
    for n in named:
        assert f"range {n} [{-magnitude:.6g}, {magnitude:.6g}]" in text, text
    assert "cannot be held in fixed point" in text and "-bit container" in text
    m = re.search(r"shift its .* by (\d+) bits in a (\d+)-bit container", text)
    assert m and int(m.group(1)) >= int(m.group(2)), text


def test_tiny_ranges_throughout_scale_together_and_are_accepted(spec):
    """Every signal range at +-1e-9 (the derived constants unchanged): the formats move together,
    no shift leaves its container, and the design is proven as any other."""
    from kappa.codegen.fixed.backend import cached_build

    design = cached_build(_scaled(spec, 1e-9, *ALL_RANGES)).design
    program = design.chosen.program
    assert all(c.ok for c in design.chosen.checks)
    shifts = error_bound.shift_checks(program)
    assert shifts and max(abs(c.bits) for c in shifts) < 32


def test_every_shift_of_the_shipped_c_is_inside_its_container(spec):
    """The shift helpers the default C defines (kappa_asr<w>_<s>, kappa_shl<w>_<s>) and every
    shift the design lists: s < w, the rule the refusal above enforces."""
    from kappa.codegen.fixed.backend import cached_build

    build = cached_build(spec)
    helpers = re.findall(r"kappa_(?:asr|shl)(16|32)_(\d+)h?\(", build.files["kappa_controller_fixed.c"])
    assert helpers and all(int(s) < int(w) for w, s in helpers)
    assert all(c.ok for c in error_bound.shift_checks(build.design.chosen.program))


def test_generate_refuses_a_huge_range_in_one_line(tmp_path):
    """`kappa generate --numeric fixed` on a spec file with +-1e30 ranges: the CLI's exit code for
    a refused input (2), one line naming the range, nothing written."""
    import subprocess
    import sys
    import textwrap

    spec_file = tmp_path / "huge.py"
    spec_file.write_text(textwrap.dedent('''
        import dataclasses
        from kappa.codegen.spec import SignalRange
        from kappa.codegen.specs.lever_arm import build as lever_arm

        def build():
            spec = lever_arm()
            ranges = {n: SignalRange(n, -1e30, 1e30, r.unit) for n, r in spec.ranges.items()}
            return dataclasses.replace(spec, name="huge", ranges=ranges)
    '''))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "kappa.host.cli", "generate", "--spec", str(spec_file),
                          "--numeric", "fixed", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "range position [-1e+30, 1e+30] rad" in lines[0] and "cannot be held in fixed point" in lines[0]
    assert not out.exists() or not any(out.iterdir())
