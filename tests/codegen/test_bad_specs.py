"""A spec the toolchain cannot take fails with one clear error naming the offending part.

Checked at every entry point: `PlantSpec.validate`, the generator (`codegen.generate.render`,
which validates and then walks the spec's ode for operations the C emitter lacks) and the CLI
(`kappa generate --spec FILE`: exit code 2 and one line on stderr).
"""

from __future__ import annotations

import dataclasses
import textwrap

import casadi as ca
import pytest

from kappa.codegen import generate as gen
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.errors import SpecError
from kappa.codegen.specs import load_spec
from kappa.codegen.sx_ops import UnsupportedOpError


def _lever():
    return load_spec("lever_arm")


def _not_second_order():
    s = _lever()
    return dataclasses.replace(s, ode=(s.velocity, s.acceleration, s.position))


def _first_row_not_velocity():
    s = _lever()
    return dataclasses.replace(s, ode=(2 * s.velocity, s.acceleration))


def _b_depends_on_u():
    s = _lever()
    return dataclasses.replace(s, ode=(s.velocity, s.acceleration + 0.1 * s.torque**2))


def _b_depends_on_state():
    s = _lever()
    return dataclasses.replace(s, ode=(s.velocity, s.acceleration + s.position * s.torque))


def _missing_range():
    s = _lever()
    return dataclasses.replace(s, ranges={k: v for k, v in s.ranges.items() if k != "eta"})


def _unsupported_op():
    s = _lever()
    return dataclasses.replace(s, ode=(s.velocity, s.acceleration + 0.01 * ca.erf(s.velocity)))


BAD = [
    (_not_second_order, SpecError, r"ode must have two rows .* only second-order plants"),
    (_first_row_not_velocity, SpecError, r"ode\[0\] must be the velocity .* not in second-order form"),
    (_b_depends_on_u, SpecError, r"b = d\(x2'\)/du = .* depends on the input u"),
    (_b_depends_on_state, SpecError, r"depends on the state; eq. 1 needs a constant b"),
    (_missing_range, SpecError, r"missing signal range 'eta'"),
    (_unsupported_op, UnsupportedOpError, r"ode\[1\] \(x2'\): operation erf \(OP_ERF\) .* not supported by the C emitter"),
]


@pytest.mark.parametrize("build, error, message", BAD, ids=lambda x: getattr(x, "__name__", ""))
def test_generator_refuses_with_one_clear_error(build, error, message):
    spec = build()
    with pytest.raises(error, match=message) as info:
        gen.render(spec)
    assert "\n" not in str(info.value)
    assert isinstance(info.value, SpecError) and isinstance(info.value, ValueError)


def test_unsupported_op_is_reported_even_when_the_options_leave_the_model_out():
    spec = _unsupported_op()
    assert not ControllerOptions().model_assisted  # the default step does not contain f_nom ...
    with pytest.raises(UnsupportedOpError, match=r"spec 'lever_arm': ode\[1\]"):
        gen.render(spec)  # ... but the spec itself is refused


def test_unsupported_op_in_a_step_names_the_function_and_its_outputs():
    from kappa.codegen import sx_ops

    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    fn = ca.Function("law", [x, y], [x + y, ca.erf(x) * y, 2 * y], ["x", "y"], ["a", "b", "c"])
    with pytest.raises(UnsupportedOpError, match=r"operation erf \(OP_ERF\) at instruction \d+ of law \(feeds b\)"):
        sx_ops.from_function(fn)


def test_cli_prints_one_line_and_exits_2(tmp_path, capsys):
    from kappa.host.cli import main

    path = tmp_path / "bad_spec.py"
    path.write_text(textwrap.dedent("""
        import casadi as ca
        import dataclasses
        from kappa.codegen.specs import lever_arm

        def build():
            s = lever_arm.build()
            return dataclasses.replace(s, ode=(s.velocity, s.acceleration + 0.01 * ca.erf(s.position)))
    """))
    assert main(["generate", "--spec", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert err.startswith("kappa generate: error: spec 'lever_arm': ode[1] (x2'): operation erf")
    assert not (tmp_path / "out").exists()
