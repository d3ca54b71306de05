"""A spec the toolchain cannot take fails with one clear error naming the offending part.

Checked at every entry point: `PlantSpec.validate`, the generator (`codegen.generate.render`,
which validates and then walks the spec's ode for operations the C emitter lacks) and the CLI
(`kappa generate --spec FILE`: exit code 2 and one line on stderr).
"""

from __future__ import annotations

import dataclasses
import re
import textwrap

import casadi as ca
import pytest

from kappa.codegen import c_format, generate as gen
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
    assert err.startswith(f"kappa generate: error: spec 'lever_arm' (file {path}): ode[1] (x2'): operation erf")
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- spec files through the CLI
#: the head of every spec file below; BODY is the rest of build()
SPEC_FILE = """\
import dataclasses, math, sys
import casadi as ca
from kappa.codegen.specs import lever_arm
from kappa.codegen.spec import PhysicalParameter, SignalRange, Tunable, standard_tunables

def build():
    s = lever_arm.build()
    r = dict(s.ranges)
    def drift(extra):  # the lever arm with `extra` added to x2'
        return dataclasses.replace(s, ode=(s.velocity, s.acceleration + extra(s.position, s.velocity)))
"""

#: (id, text after the head (indented into build) or a whole file, CLI flags, message regex); each
#: defect the outside attack found, and one case per rule of PlantSpec.validate and load_spec
FILE_CASES = [
    # loading: the file and build() are code, every way out of them is one line
    ("build_raises", "    raise RuntimeError('boom\\nsecond line')", [], r"build\(\) raised RuntimeError: boom second line$"),
    ("exit_in_file", "import sys\nsys.exit(0)\n", [], r"running the file called sys.exit\(0\)"),
    ("exit_in_build", "    sys.exit(0)", [], r"build\(\) called sys.exit\(0\)"),
    ("exit_code_in_build", "    sys.exit('bye')", [], r"build\(\) called sys.exit\('bye'\)"),
    ("loop_in_build", "    while True:\n        pass", [], r"build\(\) did not finish within 1 s"),
    ("loop_swallowing", "    while True:\n        try:\n            pass\n        except BaseException:\n            pass",
     [], r"build\(\) did not finish within 1 s"),
    ("sleep_in_file", "import time\ntime.sleep(600)\n", [], r"running the file did not finish within 1 s"),
    ("syntax_error", "def build(:\n", [], r"running the file raised SyntaxError"),
    ("no_build", "x = 1\n", [], r"defines no build\(\) function"),
    ("build_returns_int", "    return 3", [], r"build\(\) returned int, not PlantSpec"),
    # names: pasted into C identifiers, file names and CasADi Function names
    ("empty_name", "    return dataclasses.replace(s, name='')", [], r"spec name '' is not allowed"),
    ("path_name", "    return dataclasses.replace(s, name='../x')", [], r"spec name '../x' is not allowed"),
    ("double_underscore_name", "    return dataclasses.replace(s, name='a__b')", [], r"spec name 'a__b' is not allowed"),
    ("long_name", "    return dataclasses.replace(s, name='a' * 17)", [], r"spec name 'a{17}' is not allowed: up to 16"),
    ("tunable_name", "    return dataclasses.replace(s, tunables=s.tunables + (Tunable('gain-x', 0, 0, 1, ''),))",
     [], r"tunable name 'gain-x' is not allowed"),
    ("tunable_macro_clash", "    return dataclasses.replace(s, tunables=s.tunables + (Tunable('Sample_Time', 0, 0, 1, ''),))",
     [], r"tunable names repeat when upper-cased"),
    ("range_name", "    r['bad key'] = r['eta']\n    return dataclasses.replace(s, ranges=r)", [],
     r"range name 'bad key' is not allowed"),
    ("symbol_name", "    p = PhysicalParameter('a b', 1.0, '')\n"
                    "    return dataclasses.replace(s, physical=s.physical + (p,))", [],
     r"physical parameter name 'a b' is not allowed"),
    ("symbol_clash", "    p = PhysicalParameter('theta', 1.0, 'rad')\n"
                     "    return dataclasses.replace(s, physical=s.physical + (p,))", [],
     r"the names \['theta'\] are used by more than one symbol or physical parameter"),
    # types: untrusted fields of the wrong kind
    ("doc_not_text", "    return dataclasses.replace(s, doc=None)", [], r"doc must be a string, got NoneType"),
    ("unit_not_utf8", "    return dataclasses.replace(s, units={**s.units, 'torque': 'N \\ud800 m'})", [],
     r"unit of torque 'N \\ud800 m' is not valid text: surrogates not allowed"),
    ("units_missing", "    return dataclasses.replace(s, units={'position': 'rad'})", [],
     r"units must be a dict with exactly the keys position, velocity, torque"),
    ("value_not_number", "    p = PhysicalParameter('c', '3', '')\n"
                         "    return dataclasses.replace(s, physical=s.physical + (p,))", [],
     r"physical parameter c: value must be a number, got str '3'"),
    ("ranges_not_ranges", "    return dataclasses.replace(s, ranges={'position': (-1, 1)})", [],
     r"ranges must be a dict of name -> SignalRange"),
    ("tunables_not_tunables", "    return dataclasses.replace(s, tunables=('h',))", [],
     r"tunables must be a tuple of Tunable"),
    ("bounds_not_numbers", "    return dataclasses.replace(s, input_bounds=(-1.0, '1'))", [],
     r"input_bounds must be two numbers"),
    ("range_bound_not_number", "    r['eta'] = SignalRange('eta', -1, None, '')\n    return dataclasses.replace(s, ranges=r)",
     [], r"range 'eta': max must be a number, got NoneType"),
    # the form of eq. 1-3 (PlantSpec.validate's rules)
    ("not_a_symbol", "    return dataclasses.replace(s, torque=2 * s.torque)", [], r"torque must be one scalar SX symbol"),
    ("physical_repeat", "    return dataclasses.replace(s, physical=s.physical + s.physical[:1])", [],
     r"physical parameter names repeat"),
    ("physical_not_finite", "    p = PhysicalParameter('c', math.inf, '')\n"
                            "    return dataclasses.replace(s, physical=s.physical + (p,))", [],
     r"physical parameter c is not finite"),
    ("three_rows", "    return dataclasses.replace(s, ode=(s.velocity, s.acceleration, s.position))", [],
     r"the ode must have two rows .* only second-order plants"),
    ("row_not_scalar", "    return dataclasses.replace(s, ode=(s.velocity, ca.vertcat(s.acceleration, 1)))", [],
     r"each ode row must be a scalar expression"),
    ("first_row", "    return dataclasses.replace(s, ode=(2 * s.velocity, s.acceleration))", [],
     r"ode\[0\] must be the velocity .* not in second-order form"),
    ("undeclared_symbol", "    return drift(lambda x, v: ca.SX.sym('k'))", [], r"ode\[1\] uses undeclared symbols \['k'\]"),
    ("b_depends_on_u", "    return drift(lambda x, v: 0.1 * s.torque**2)", [], r"depends on the input u"),
    ("b_depends_on_state", "    return drift(lambda x, v: x * s.torque)", [], r"depends on the state"),
    ("b_zero", "    return dataclasses.replace(s, ode=(s.velocity, 0 * s.torque + s.position))", [], r"b != 0 needed"),
    ("input_bounds", "    return dataclasses.replace(s, input_bounds=(0.1, 1.0))", [], r"U_min <= 0 <= U_max"),
    ("missing_range", "    del r['eta']\n    return dataclasses.replace(s, ranges=r)", [], r"missing signal range 'eta'"),
    ("range_not_finite", "    r['eta'] = SignalRange('eta', -1, math.inf, '')\n    return dataclasses.replace(s, ranges=r)",
     [], r"range 'eta' = \[-1, inf\] must be finite with min < max"),
    ("tunable_repeat", "    return dataclasses.replace(s, tunables=s.tunables + s.tunables[:1])", [],
     r"tunable names repeat: \['prediction_time'"),
    ("missing_tunable", "    return dataclasses.replace(s, tunables=s.tunables[1:])", [], r"missing tunable 'prediction_time'"),
    ("tunable_kind", "    return dataclasses.replace(s, tunables=s.tunables + (Tunable('x', 0, 0, 1, '', kind='bool'),))",
     [], r"tunable x has kind 'bool'"),
    ("tunable_default", "    return dataclasses.replace(s, tunables=s.tunables + (Tunable('x', 2, 0, 1, ''),))",
     [], r"tunable x needs finite min <= default <= max"),
    ("tunable_positive", "    t = tuple(dataclasses.replace(t, min=0.0) if t.name == 'sample_time' else t"
     " for t in s.tunables)\n    return dataclasses.replace(s, tunables=t)", [], r"tunable sample_time must have min > 0"),
    ("control_weight", "    t = tuple(dataclasses.replace(t, min=-1.0) if t.name == 'control_weight' else t"
     " for t in s.tunables)\n    return dataclasses.replace(s, tunables=t)", [], r"control_weight must have min >= 0"),
    ("torque_limit", "    return dataclasses.replace(s, tunables=standard_tunables(5.0))", [], r"torque_limit range"),
    ("unsupported_op", "    return drift(lambda x, v: 0.01 * ca.erf(x))", [], r"ode\[1\] \(x2'\): operation erf"),
    # a model-assisted law evaluates f_nom: finite and smooth over the declared ranges
    ("model_inverse_cos", "    return drift(lambda x, v: 0.01 / ca.cos(x))", ["--model-assisted"],
     r"a model-assisted law needs f_nom finite and smooth .* f_nom = -?[0-9.]+e\+1[0-9] at theta = -?1\.5708"
     r" rad, omega = \S+ rad/s is outside the declared eta range \[-100, 100\]"),
    ("model_log", "    return drift(lambda x, v: ca.log(x))", ["--model-assisted"],
     r"f_nom = nan at theta = -3\.14159 rad, omega = -20 rad/s$"),
    ("model_sinc", "    return drift(lambda x, v: ca.sin(x) / x)", ["--model-assisted"],
     r"f_nom = nan at theta = 0 rad, omega = -20 rad/s$"),
    ("model_sign", "    return drift(lambda x, v: 0.5 * ca.sign(v))", ["--model-assisted"],
     r"f_nom jumps by 0\.5 rad/s\^2 at theta = \S+ rad, omega = -?\d\S*e-\d+ rad/s \(not continuous"),
    ("model_gradient", "    return drift(lambda x, v: ca.sqrt(x**2 + v**2))", ["--model-assisted"],
     r"d f_nom / d theta = nan at theta = 0 rad, omega = 0 rad/s$"),
]

def _spec_file(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.py"
    whole = not text.startswith("    ")  # a whole file, not the rest of build()
    path.write_text(text if whole else SPEC_FILE + text + "\n")
    return path


@pytest.mark.parametrize("name, text, flags, message", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_a_bad_spec_file_gives_one_line_naming_the_file_and_the_rule(tmp_path, capsys, monkeypatch, name, text,
                                                                     flags, message):
    from kappa.host.cli import main

    monkeypatch.setenv("KAPPA_SPEC_TIMEOUT", "1")
    path = _spec_file(tmp_path, name, text)
    out = tmp_path / "out"
    assert main(["generate", "--spec", str(path), "--out", str(out), *flags]) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith("kappa generate: error: ") and "Traceback" not in err
    assert str(path) in err  # the file is named, whichever stage refused it
    assert re.search(message, err.rstrip("\n")), err
    assert captured.out == "" and not out.exists()  # nothing written


def test_the_deadline_holds_in_another_thread(tmp_path, monkeypatch):
    """Away from the main thread (no SIGALRM) the watchdog thread's asynchronous exception stops a
    pure-Python loop, even one that swallows every exception it can."""
    import threading

    monkeypatch.setenv("KAPPA_SPEC_TIMEOUT", "0.5")
    path = _spec_file(tmp_path, "loop", dict((c[0], c[1]) for c in FILE_CASES)["loop_swallowing"])
    errors = []

    def load():
        try:
            load_spec(str(path))
        except SpecError as exc:
            errors.append(str(exc))

    thread = threading.Thread(target=load)
    thread.start()
    thread.join(30)
    assert not thread.is_alive()
    assert errors == [f"spec file {path}: build() did not finish within 0.5 s (KAPPA_SPEC_TIMEOUT)"]


def test_a_bad_timeout_setting_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("KAPPA_SPEC_TIMEOUT", "-1")
    path = _spec_file(tmp_path, "fine", "    return s")
    with pytest.raises(SpecError, match=r"KAPPA_SPEC_TIMEOUT='-1': a positive number of seconds"):
        load_spec(str(path))
    monkeypatch.setenv("KAPPA_SPEC_TIMEOUT", "5")
    assert load_spec(str(path)).hash == load_spec("lever_arm").hash  # the source is not part of the identity


def test_the_model_check_accepts_the_smooth_models():
    """The built-ins, the every-function test plant and a steep but smooth tanh pass the check
    their model-assisted laws run (a false refusal would block them)."""
    from kappa.codegen import model_check
    from support import SPECS

    for spec in (load_spec("lever_arm"), load_spec("damped_pendulum"), load_spec(str(SPECS / "every_function.py"))):
        model_check._Checker(spec).run()
    s = load_spec("lever_arm")
    steep = dataclasses.replace(s, ode=(s.velocity, s.acceleration + 5 * ca.tanh(s.velocity / 1e-3)))
    model_check._Checker(steep.validate()).run()


# --------------------------------------------------------------------------- hostile text in units and docs
C_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]  # -std=c99: trigraphs are live


def _hostile():
    from support import SPECS

    return SPECS / "hostile_text.py"


def _fragments():
    import importlib.util

    module_spec = importlib.util.spec_from_file_location("hostile_text", _hostile())
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


def test_a_header_compiles_whatever_text_the_units_and_docs_hold(tmp_path, capsys):
    """tests/specs/hostile_text.py puts comment ends, backslash-newlines, quotes, NUL, a trigraph,
    printf and Jinja syntax and non-ASCII (a bidi override too) into every unit and doc. The
    generated C compiles warning-free, alone and inside the firmware, is ASCII, and the manifest
    keeps every text exactly."""
    import json
    import subprocess

    from kappa.host.cli import main
    from support import REPO

    out = tmp_path / "gen"
    assert main(["generate", "--spec", str(_hostile()), "--out", str(out)]) == 0
    capsys.readouterr()
    for name in ("kappa_config.h", "kappa_controller.h", "kappa_controller.c", "kappa_manifest.json"):
        (out / name).read_bytes().decode("ascii")  # no raw non-ASCII byte anywhere
    proc = subprocess.run(["gcc", *C_FLAGS, "-fsyntax-only", str(out / "kappa_controller.c")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    src = REPO / "firmware" / "src"
    for unit in ("app.c", "params.c", "control.c"):  # the firmware pastes KAPPA_SPEC_NAME and the tables
        proc = subprocess.run(["gcc", *C_FLAGS, "-fsyntax-only", f"-I{src}", f"-I{out}", "-DF_CPU=16000000UL",
                               str(src / unit)], capture_output=True, text=True)
        assert proc.returncode == 0, (unit, proc.stderr)
    spec = load_spec(str(_hostile()))
    doc = json.loads((out / "kappa_manifest.json").read_text())
    evil = _fragments().EVIL
    assert doc["spec"]["doc"] == spec.doc and evil in spec.doc
    assert doc["units"] == spec.units
    assert [p["doc"] for p in doc["parameters"]] == [t.doc for t in spec.tunables]
    assert [p["unit"] for p in doc["parameters"]] == [t.unit for t in spec.tunables]
    assert {k: r["unit"] for k, r in doc["ranges"].items()} == {k: r.unit for k, r in spec.ranges.items()}


@pytest.mark.slow
def test_the_fixed_point_files_compile_whatever_text_the_units_and_docs_hold(tmp_path, capsys):
    import subprocess

    from kappa.host.cli import main

    out = tmp_path / "gen"
    assert main(["generate", "--numeric", "fixed", "--spec", str(_hostile()), "--out", str(out)]) == 0
    capsys.readouterr()
    for name in ("kappa_controller_fixed.h", "kappa_controller_fixed.c", "kappa_fixed.json"):
        (out / name).read_bytes().decode("ascii")
    proc = subprocess.run(["gcc", *C_FLAGS, "-fsyntax-only", str(out / "kappa_controller_fixed.c")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


HOSTILE_STRINGS = ["plain", 'a "quoted" \\ back\\', "??/ ??= ??( trigraphs", "new\nline\r\ttab\x00nul\x7f",
                   "\u00b0 \u202e \U0001F600 caf\u00e9 0\u00b7m", "\\x41\\101 %s %n", "*/ /* */", "\xe9a\xe9f"]


def test_c_string_literals_hold_the_text_byte_for_byte(tmp_path):
    """The compiler itself decodes each literal: a program writes its bytes, which must be the
    text's UTF-8 exactly (a hex escape followed by a hex digit, or a live trigraph, would differ)."""
    import subprocess

    lines = [f"    fwrite({c_format.c_string(t)}, 1, sizeof {c_format.c_string(t)} - 1, stdout); putchar(0);"
             for t in HOSTILE_STRINGS]
    c = tmp_path / "strings.c"
    c.write_text("#include <stdio.h>\nint main(void)\n{\n" + "\n".join(lines) + "\n    return 0;\n}\n")
    subprocess.run(["gcc", *C_FLAGS, str(c), "-o", str(tmp_path / "strings")], check=True, capture_output=True)
    got = subprocess.run([str(tmp_path / "strings")], check=True, capture_output=True).stdout
    assert got == b"".join(t.encode("utf-8") + b"\0" for t in HOSTILE_STRINGS)
    assert all(" " <= ch <= "~" for t in HOSTILE_STRINGS for ch in c_format.c_string(t))


def test_c_comments_cannot_be_broken_out_of(tmp_path):
    """Each hostile text inside a block comment, followed by code that must still be seen: a
    comment ended early, a line spliced or a trigraph would break the build or hide `int kept`."""
    import subprocess

    texts = HOSTILE_STRINGS + ["ends with a backslash \\", "ends with ??/", "/*/", "**//**", "\u2028line sep"]
    body = "".join(f"/* {c_format.c_comment(t)} */\nint kept_{i} = {i};\n" for i, t in enumerate(texts))
    c = tmp_path / "comments.c"
    c.write_text(body + "int main(void) { return " + " + ".join(f"kept_{i}" for i in range(len(texts))) + "; }\n")
    proc = subprocess.run(["gcc", *C_FLAGS, str(c), "-o", str(tmp_path / "comments")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(tmp_path / "comments")])
    assert run.returncode == sum(range(len(texts)))
    for t in texts:
        assert "*/" not in c_format.c_comment(t) and "/*" not in c_format.c_comment(t)
        assert all(" " <= ch <= "~" for ch in c_format.c_comment(t))
    assert c_format.c_comment("N\u00b7m") == "N<U+00B7>m" and c_format.c_comment("a\nb") == "a b"
