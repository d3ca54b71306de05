"""The spec: validation names what is wrong, the hash is stable, tunables refuse bad values."""

import subprocess
import sys
import textwrap

import casadi as ca
import pytest

from kappa.codegen.errors import ParameterError, SpecError
from kappa.codegen.spec import PhysicalParameter, PlantSpec, SignalRange, standard_tunables
from kappa.codegen.specs import BUILTIN_SPECS, load_spec


def make_spec(**changes) -> PlantSpec:
    """A small valid spec (a mass with a spring), with fields replaced by `changes`."""
    x, v, u = ca.SX.sym("x"), ca.SX.sym("v"), ca.SX.sym("u")
    k = PhysicalParameter("k", 2.0, "N m/rad")
    fields = dict(
        name="spring",
        doc="test",
        position=x,
        velocity=v,
        torque=u,
        ode=(v, -k.symbol * x + 3.0 * u),
        physical=(k,),
        input_bounds=(-1.0, 1.0),
        ranges={
            "position": SignalRange("position", -1, 1, "rad"),
            "velocity": SignalRange("velocity", -1, 1, "rad/s"),
            "acceleration": SignalRange("acceleration", -1, 1, "rad/s^2"),
            "eta": SignalRange("eta", -1, 1, "rad/s^2"),
        },
        tunables=standard_tunables(torque_limit=1.0),
    )
    symbols = {"x": x, "v": v, "u": u, "k": k.symbol}
    for key, value in changes.items():
        fields[key] = value(symbols) if callable(value) else value
    return PlantSpec(**fields)


def test_valid_spec_and_builtins_validate():
    make_spec().validate()
    for name in BUILTIN_SPECS:
        assert load_spec(name).name == name


def test_lever_arm_model_matches_paper(spec):
    # eq. 46-51 computed by hand: I_o = m1 r1^2 + m2 r2^2, b = 1/I_o, f = -G/I_o
    inertia = 0.5 * 0.14**2 + 0.6 * 0.15**2
    assert spec.b_nominal == pytest.approx(1 / inertia, rel=1e-14)
    f = ca.Function("f", [spec.position, spec.velocity, spec.physical_symbols], [spec.drift])
    theta = 0.3
    expected = -(0.5 * 9.81 * 0.14 - 0.6 * 9.81 * 0.15) * ca.cos(theta) / inertia
    assert float(f(theta, 0.0, spec.physical_nominal)) == pytest.approx(float(expected), rel=1e-14)
    assert spec.input_bounds == (-0.98, 0.98)


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(ode=lambda s: (s["v"],)), "two rows"),
        (dict(ode=lambda s: (2 * s["v"], s["u"])), "not in second-order form"),
        (dict(ode=lambda s: (s["v"], s["u"] ** 2)), "depends on the input u"),
        (dict(ode=lambda s: (s["v"], ca.cos(s["x"]) * s["u"])), "depends on the state"),
        (dict(ode=lambda s: (s["v"], 0 * s["u"] + s["x"])), "b != 0"),
        (dict(ode=lambda s: (s["v"], ca.SX.sym("mystery") + s["u"])), "undeclared symbols .*mystery"),
        (dict(input_bounds=(0.1, 1.0)), "U_min <= 0 <= U_max"),
        (dict(ranges={}), "missing signal range 'position'"),
        (dict(tunables=standard_tunables(1.0)[1:]), "missing tunable 'prediction_time'"),
        (dict(tunables=standard_tunables(5.0)), "torque_limit range"),
    ],
)
def test_bad_specs_are_refused_naming_the_part(changes, message):
    with pytest.raises(SpecError, match=message):
        make_spec(**changes).validate()


def test_missing_range_bounds_named():
    ranges = dict(make_spec().ranges)
    ranges["eta"] = SignalRange("eta", 0.0, float("inf"), "rad/s^2")
    with pytest.raises(SpecError, match="range 'eta'"):
        make_spec(ranges=ranges).validate()


def test_hash_is_stable_across_processes(spec):
    code = "from codegen.specs import load_spec; print(load_spec().hash)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == spec.hash == load_spec().hash
    assert len(spec.hash) == 64 and spec.hash32 == int(spec.hash[:8], 16)


def test_hash_changes_with_the_model():
    base = make_spec()
    changed = make_spec(ode=lambda s: (s["v"], -s["k"] * s["x"] + 3.001 * s["u"]))
    assert base.hash != changed.hash


def test_spec_from_file(tmp_path):
    path = tmp_path / "my_plant.py"
    path.write_text(textwrap.dedent("""
        from kappa.codegen.specs.lever_arm import build as lever
        def build():
            return lever()
    """))
    assert load_spec(str(path)).hash == load_spec().hash
    with pytest.raises(SpecError, match="not a built-in"):
        load_spec(str(tmp_path / "nope.py"))
    bad = tmp_path / "broken.py"
    bad.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(SpecError, match="boom"):
        load_spec(str(bad))


def test_tunable_check_refuses_with_reason(spec):
    h = spec.tunable("prediction_time")
    assert h.check(0.3) == 0.3
    with pytest.raises(ParameterError, match=r"prediction_time: 5 s is outside \[0.02, 1\]"):
        h.check(5.0)
    with pytest.raises(ParameterError, match="not a finite number"):
        h.check(float("nan"))
    with pytest.raises(ParameterError, match="not a whole number"):
        spec.tunable("reference_mode").check(1.5)
    with pytest.raises(ParameterError, match="unknown parameter 'hh'"):
        spec.tunable("hh")
