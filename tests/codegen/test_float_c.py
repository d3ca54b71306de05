"""The float32 back end: op lists, the emitted C, generation, and equivalence with CasADi.

Equivalence bound (asserted per case, and stated here). For every op list the back end emits,
`codegen.float_c.rounding_error_bound` computes a running forward bound B: each correctly rounded
float32 op adds 2^-24 |result| and passes on its operands' bounds through the op's Lipschitz
factor over the error interval (a*b: |b| ea + |a| eb + ea eb; a/b: (ea + |r| eb)/(|b| - eb);
a clamp passes on the chosen operand's bound; cos, exp, tanh get 4 units of max(|r|, 1)). With
the C and CasADi given the same float32 inputs (state, measurement, reference and the C's own
derived constants), every output must satisfy |C - CasADi| <= B, and for the torque
B <= 1e-5 N m + 1e-5 |u| must hold at every sampled case, so the issue's tolerance follows from
the analysis and not only from the samples. End to end (CasADi's derived constants from the
float64 tunables, the C's from the float32 ones) the issue's tolerance is asserted directly.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from support import REPO, SPECS
from kappa.codegen import paths
from kappa.codegen import float_c, generate as gen, sx_ops
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.specs import load_spec
from kappa.host.sil import SilController

N_CASES = 100_000
CONFIGS = [("lever_arm", ControllerOptions(d, m)) for d in ("euler", "zoh", "current") for m in (False, True)]
CONFIGS += [("damped_pendulum", ControllerOptions("current", m)) for m in (False, True)]
CONFIGS += [("lever_arm", ControllerOptions("current", True, "gyro"))]


#: a user spec whose model calls atan, sinh, cosh, log, asin and acos (the other generated functions)
EVERY_FUNCTION = (str(SPECS / "every_function.py"),
                  ControllerOptions("current", True))


def _id(config):
    return f"{Path(config[0]).stem}-{config[1].label}"


# --------------------------------------------------------------------------- op lists
def test_from_function_resolves_reused_work_slots():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    expr = [ca.sin(x) * y + ca.cos(x * y), ca.fmax(x, y) - ca.sqrt(ca.fabs(y)) / 3.0, ca.exp(-x) * x**3]
    fn = ca.Function("f", [x, y], [ca.vertcat(*expr[:2]), expr[2]])  # default options: slots reused
    assert fn.sz_w() < fn.n_instructions()
    ops = sx_ops.from_function(fn)
    rng = np.random.default_rng(0)
    xs, ys = rng.uniform(-2, 2, (1, 50)), rng.uniform(-2, 2, (1, 50))
    mine = ops.evaluate(xs, ys)
    ref = fn.map(50)(xs, ys)
    for a, b in zip(mine, ref):
        np.testing.assert_allclose(a, np.array(b), rtol=1e-14, atol=1e-14)
    assert [p.name for p in ops.inputs] == ["i0", "i1"] and [p.size for p in ops.outputs] == [2, 1]


def test_simplify_merges_repeated_subexpressions_and_folds_constants():
    kappa = gen.emitted_functions(load_spec()).kappa
    ops = sx_ops.from_function(kappa)
    assert ops.count("fabs") == 2  # casadi writes |u_unc| twice in eq. 22
    simple = ops.simplify()
    assert simple.count("fabs") == 1 and simple.count("lt") == 1
    x = ca.SX.sym("x")
    folded = sx_ops.from_function(ca.Function("g", [x], [x * (ca.SX(2.0) * 3.0 + ca.exp(ca.SX(0.0)))])).simplify()
    assert [op.value for op in folded.ops if op.kind == "const"] == [7.0]


def test_absorb_negations_computes_the_same_values_with_fewer_negations():
    """The fixed-point design's rewrite (sx_ops.OpList.absorb_negations): every negation whose
    operand is made of sums, differences, products and constants goes, the rest stays, and the
    values are those of the original (float64; the rewrite only reassociates, so within a few
    units of rounding of the terms: rtol 1e-12 on values of order 1)."""
    a, b, c, u = (ca.SX.sym(n) for n in "abcu")
    outs = [-(a - b), -((u + c) - b), -(3.0 * (a - b)), -(-a), -(a * ca.sin(b)), -ca.sin(a)]
    ops = sx_ops.from_function(ca.Function("f", [a, b, c, u], outs)).simplify()
    absorbed = ops.absorb_negations()
    assert ops.count("neg") >= 4 and absorbed.count("neg") == 2   # -(a sin b) and -sin a stay
    rng = np.random.default_rng(5)
    xs = [rng.uniform(-2, 2, (1, 400)) for _ in range(4)]
    for x, y in zip(ops.evaluate(*xs), absorbed.evaluate(*xs)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    # the lever arm's fixed step: u_unc = -S and u = clamp(-(kappa_w S)) lose both negations
    from kappa.codegen.fixed.design import FIXED_OUTPUTS
    step = sx_ops.from_function(gen.emitted_functions(load_spec()).controller.step)
    step = step.select_outputs(FIXED_OUTPUTS).simplify()
    assert step.count("neg") == 2 and step.absorb_negations().count("neg") == 0
    inputs = [rng.uniform(-2, 2, (p.size, 400)) for p in step.inputs]
    for x, y in zip(step.evaluate(*inputs), step.absorb_negations().evaluate(*inputs)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-9 * np.max(np.abs(x)))


def test_select_outputs_drops_kappa_and_its_division():
    step = sx_ops.from_function(gen.emitted_functions(load_spec()).controller.step)
    assert step.count("div") == 1
    without = step.select_outputs(["u", "state_next", "u_unc", "estimate"])
    assert without.count("div") == 0 and [p.name for p in without.outputs] == ["u", "state_next", "u_unc", "estimate"]


@pytest.mark.parametrize("config", CONFIGS, ids=_id)
def test_backend_passes_keep_the_function(config):
    spec_name, options = config
    ops = sx_ops.from_function(gen.emitted_functions(load_spec(spec_name), options).step)
    prepared = float_c.prepare(ops)
    assert prepared.count("div") == 0  # divisions by constants became products
    rng = np.random.default_rng(3)
    inputs = [rng.uniform(-2, 2, (p.size, 200)) for p in ops.inputs]
    for a, b in zip(ops.evaluate(*inputs), prepared.evaluate(*inputs)):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_inputs_reaching():
    ops = sx_ops.from_function(gen.emitted_functions(load_spec()).step).simplify()
    names = {ops.inputs[i].name for i, _ in ops.inputs_reaching("u_unc")}
    assert names == {"state", "y", "r", "rd", "rdd", "derived"}  # gyro unused with the observer's velocity


def test_clamped_operands_name_what_a_clamp_can_hide():
    """The default step clamps the innovation y - xh1, and xh1 reaches u_unc only through that
    clamp: the innovation is the value the step checks for finiteness itself. Without the
    limit nothing is clamped on the way to u_unc."""
    ops = sx_ops.from_function(gen.emitted_functions(load_spec()).step).simplify()
    unclamped = {(ops.inputs[i].name, e) for i, e in ops.inputs_reaching("u_unc", through_clamps=False)}
    assert ("state", 0) not in unclamped and ("state", 1) in unclamped and ("y", 0) in unclamped
    (k,) = ops.clamped_operands("u_unc")
    assert ops.ops[k].kind == "sub"
    assert {ops.inputs[ops.ops[a].port[0]].name for a in ops.ops[k].args} == {"y", "state"}
    paper = sx_ops.from_function(gen.emitted_functions(load_spec(), ControllerOptions(innovation_limit=None)).step)
    assert paper.simplify().clamped_operands("u_unc") == []


@pytest.mark.parametrize(
    "value, text",
    [(42.918454935622314, "42.918453f"), (-0.98, "(-0.98f)"), (1e-9, "1e-09f"), (2.0, "2.0f"), (0.0, "0.0f")],
)
def test_c_float_literals(value, text):
    assert float_c.c_float(value) == text
    assert np.float32(float(text.strip("()f"))) == np.float32(value)


def test_bounds_round_toward_zero():
    assert float_c.c_float(0.98) == "0.98f" and float(np.float32(0.98)) > 0.98
    assert float_c.c_float_toward_zero(0.98) == "0.97999996f"
    assert float_c.c_float_toward_zero(-0.98) == "(-0.97999996f)"
    assert float_c.c_float_toward_zero(0.5) == "0.5f"


def test_c_float_refuses_what_float32_cannot_hold():
    with pytest.raises(ValueError, match="float32"):
        float_c.c_float(1e39)
    with pytest.raises(ValueError, match="float32"):
        float_c.c_float(float("nan"))


# --------------------------------------------------------------------------- the emitted C
@pytest.fixture(scope="module")
def rendered():
    return {_id(c): gen.render(load_spec(c[0]), c[1]) for c in CONFIGS + [EVERY_FUNCTION]}


def _function_body(source: str, name: str) -> str:
    start = source.index(f"{name}(", source.index(f"\n{'float' if name != 'kappa_derive' else 'static void'} {name}("))
    depth, i = 0, source.index("{", start)
    for j in range(i, len(source)):
        depth += {"{": 1, "}": -1}.get(source[j], 0)
        if depth == 0:
            return source[i:j + 1]
    raise AssertionError(name)


@pytest.mark.parametrize("config", CONFIGS, ids=_id)
def test_generated_c_follows_the_contract(rendered, config):
    files = rendered[_id(config)]
    spec = load_spec(config[0])
    assert set(files) == {"kappa_config.h", "kappa_controller.h", "kappa_controller.c", "kappa_manifest.json"}
    for name in ("kappa_config.h", "kappa_controller.h", "kappa_controller.c"):
        text = files[name]
        assert "DO NOT EDIT" in text and spec.hash in text and gen.GENERATOR_VERSION in text and spec.name in text
        assert not re.search(r"\b(double|malloc|free|int64_t|uint64_t|long long)\b", text)
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        for literal in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?|\d+e[-+]?\d+)(?![\w.])", code):
            raise AssertionError(f"{name}: float literal {literal} without f suffix")
    c = files["kappa_controller.c"]
    assert 'extern "C"' in files["kappa_controller.h"]
    for eq in ("eq. 10-11 and 21", "eq. 12", "eq. 22", "eq. 41"):
        assert eq in c
    step = _function_body(c, "kappa_step")
    assert "/" not in re.sub(r"/\*.*?\*/", "", step, flags=re.S), "a division in kappa_step"
    assert "kappa_derive" not in step and "expf" not in step
    c_code = re.sub(r"/\*.*?\*/", "", c, flags=re.S)
    used = set(re.findall(r"\b([a-z]+f)\(", c_code))
    libm = used & {"cosf", "sinf", "tanhf", "expf", "fabsf", "sqrtf", "logf", "powf", "tanf", "atan2f"}
    assert libm == {"fabsf"}   # exp, sin, cos, tanh are generated (codegen.float_functions)
    functions = set(re.findall(r"\b(kappa_(?:exp|sin|cos|tanh)f)\(", c_code))
    expected = {"kappa_expf"} if config[1].discretisation != "euler" else set()
    if config[1].model_assisted:
        expected |= {"kappa_cosf"} if config[0] == "lever_arm" else {"kappa_sinf", "kappa_tanhf", "kappa_expf"}
    assert functions == expected


def test_config_header_and_manifest_agree(rendered):
    spec = load_spec()
    files = rendered[_id(("lever_arm", ControllerOptions()))]
    config = files["kappa_config.h"]
    assert f"#define KAPPA_SPEC_HASH 0x{spec.hash32:08X}UL" in config
    assert f"#define KAPPA_PARAM_COUNT {len(spec.tunables)}" in config
    for i, t in enumerate(spec.tunables):
        macro = t.name.upper()
        assert f"KAPPA_PARAM_{macro} = {i}" in config
        for suffix, value in (("MIN", t.min), ("MAX", t.max), ("DEFAULT", t.default)):
            assert f"#define KAPPA_{macro}_{suffix} {float_c.c_float(value)}" in config
    doc = json.loads(files["kappa_manifest.json"])
    assert doc["spec"]["hash32"] == spec.hash32 and doc["spec"]["hash"] == spec.hash
    assert doc["generator"]["version"] == gen.GENERATOR_VERSION
    assert [p["name"] for p in doc["parameters"]] == [t.name for t in spec.tunables]
    assert [p["id"] for p in doc["parameters"]] == list(range(len(spec.tunables)))
    for p in doc["parameters"]:
        assert set(p) >= {"id", "name", "unit", "kind", "min", "max", "default", "doc"}
    fields = {f["name"]: f for f in doc["telemetry"]}
    assert set(fields) >= {"t_ms", "y", "r", "u", "u_unc", "kappa", "xh1", "xh2", "xh3", "step_cycles", "overruns"}
    assert all(set(f) >= {"id", "name", "type", "unit", "scale"} for f in fields.values())
    assert doc["options"]["discretisation"] == ControllerOptions().discretisation
    assert doc["derived"] == gen.emitted_functions(spec).controller.derived_names
    for name in ("kappa_config.h", "kappa_controller.h", "kappa_controller.c"):
        assert doc["files"][name] == hashlib.sha256(files[name].encode()).hexdigest()


HOST_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wdouble-promotion"]


@pytest.mark.parametrize("config", CONFIGS + [EVERY_FUNCTION], ids=_id)
def test_compiles_warning_free_for_host_avr_and_cpp(rendered, config, tmp_path):
    for name, text in rendered[_id(config)].items():
        (tmp_path / name).write_text(text)
    c = str(tmp_path / "kappa_controller.c")
    subprocess.run(["gcc", *HOST_FLAGS, "-c", c, "-o", str(tmp_path / "host.o")], check=True, capture_output=True)
    sketch = tmp_path / "sketch.cpp"
    sketch.write_text('#include "kappa_controller.h"\nint main() { kappa_params_t p; kappa_derived_t d;'
                      ' kappa_params_init(&p, &d); return 0; }\n')
    subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-I", str(tmp_path), "-fsyntax-only",
                    str(sketch)], check=True, capture_output=True)
    if shutil.which("avr-gcc") is None:
        pytest.skip("avr-gcc absent")
    proc = subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", "-std=c99", "-Wall", "-Wextra", "-Werror",
                           "-pedantic", "-c", c, "-o", str(tmp_path / "avr.o")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# --------------------------------------------------------------------------- generation
def test_generation_is_byte_identical_across_runs_and_processes(tmp_path):
    spec = load_spec()
    first = gen.render(spec)
    assert gen.render(spec) == first
    script = ("import sys, json; from codegen import generate as g; from codegen.specs import load_spec;"
              " json.dump(g.render(load_spec()), sys.stdout)")
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True,
                         check=True)
    assert json.loads(out.stdout) == first
    written = gen.generate(spec, out_dir=tmp_path)
    assert {k: v.read_text() for k, v in written.items()} == first


def test_committed_generated_sources_are_up_to_date():
    assert gen.differences(load_spec(), paths.GENERATED_DIR) == [], "run `kappa generate` and commit firmware/generated"


def test_cli_generate_and_check(tmp_path, capsys):
    from kappa.host.cli import main

    out = tmp_path / "gen"
    assert main(["generate", "--spec", "damped_pendulum", "--discretisation", "zoh", "--out", str(out), "--json"]) == 0
    reply = json.loads(capsys.readouterr().out)
    assert reply["spec"] == "damped_pendulum" and reply["options"] == "zoh-plain-observer"
    assert main(["generate", "--spec", "damped_pendulum", "--discretisation", "zoh", "--out", str(out), "--check"]) == 0
    (out / "kappa_controller.c").write_text("/* edited */\n")
    assert main(["generate", "--spec", "damped_pendulum", "--discretisation", "zoh", "--out", str(out), "--check"]) == 1
    assert "kappa_controller.c" in capsys.readouterr().err


def test_cli_innovation_limit(tmp_path, capsys):
    """--innovation-limit reaches the C, the config header and the manifest; none is the paper's
    ESO; a limit that is not a positive number is refused by argparse (exit 2) with the reason."""
    from kappa.host.cli import main

    for flag, label, literal in (("0.1", "current-plain-observer-innov0.1", "0.1f"), ("none", "current-plain-observer-innovnone", None)):
        out = tmp_path / flag
        assert main(["generate", "--innovation-limit", flag, "--out", str(out), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["options"] == label
        manifest = json.loads((out / "kappa_manifest.json").read_text())
        assert manifest["options"]["innovation_limit"] == (None if literal is None else 0.1)
        source = (out / "kappa_controller.c").read_text()
        config = (out / "kappa_config.h").read_text()
        options = ControllerOptions(innovation_limit=None if literal is None else 0.1)
        ops = float_c.prepare(sx_ops.from_function(gen.emitted_functions(load_spec(), options).step))
        clamp = {op.name: op for op in ops.ops if op.name in ("innovation_above_lo", "innovation_limited")}
        if literal is None:
            assert not clamp and "#define KAPPA_INNOVATION_LIMIT 0.0f" in config
        else:   # the op list clamps the innovation to [-0.1, 0.1], and the C computes that op list
            lo, hi = clamp["innovation_above_lo"], clamp["innovation_limited"]
            assert lo.kind == "fmax" and hi.kind == "fmin" and ops.ops.index(lo) in hi.args
            assert {ops.ops[a].value for a in lo.args + hi.args if ops.ops[a].kind == "const"} == {-0.1, 0.1}
            assert f"kappa_fminf(innovation_above_lo, {literal})" in source
            assert f"#define KAPPA_INNOVATION_LIMIT {literal}" in config
    for bad in ("-1", "0", "inf", "lots"):
        with pytest.raises(SystemExit) as stop:
            main(["generate", "--innovation-limit", bad, "--out", str(tmp_path / "bad")])
        assert stop.value.code == 2
        assert "--innovation-limit" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    from kappa.codegen.errors import SpecError

    for bad in (0.0, -0.05, float("nan"), float("inf"), "0.05", True):
        with pytest.raises(SpecError, match="innovation_limit"):
            ControllerOptions(innovation_limit=bad).validate()


def test_both_numerics_are_registered_and_an_unknown_one_is_refused():
    """codegen.backends is the one table: --numeric's choices, each entry a Backend whose
    numeric is its key; another name is refused with the choices."""
    from kappa.codegen import backends
    from kappa.codegen.errors import KappaError

    assert backends.NUMERICS == ("float", "fixed")
    for numeric in backends.NUMERICS:
        backend = backends.get(numeric)
        assert isinstance(backend, backends.Backend) and backend.numeric == numeric
    with pytest.raises(KappaError, match="numeric back end 'double' is not available; choose from float, fixed"):
        backends.get("double")


# --------------------------------------------------------------------------- equivalence
def _random_cases(spec, n, seed):
    rng = np.random.default_rng(seed)
    r = spec.ranges

    def u(name):
        return rng.uniform(r[name].min, r[name].max, n)

    # the ESO's third state is eta / b [N m] (codegen.observer)
    states = np.stack([u("position"), u("velocity"), u("eta") / spec.b_nominal], 1).astype(np.float32)
    inputs = np.stack([u("position"), u("velocity"), u("position"), u("velocity"), u("acceleration")], 1)
    return states, inputs.astype(np.float32)


def _casadi(fns, states, inputs, derived):
    n = len(states)
    res = fns.controller.step.map(n)(states.T.astype(float), *[inputs[:, i].astype(float) for i in range(5)],
                                     np.tile(np.asarray(derived, float)[:, None], (1, n)))
    u, kappa, nxt, u_unc, est = (np.array(x) for x in res)
    return u.ravel(), kappa.ravel(), nxt, u_unc.ravel(), est


@pytest.mark.parametrize("config", CONFIGS + [EVERY_FUNCTION], ids=_id)
def test_step_matches_casadi_within_the_float32_bound(config):
    spec_name, options = config
    spec = load_spec(spec_name)
    fns = gen.emitted_functions(spec, options)
    sil = SilController(spec, options=options)
    derived = sil.derived_values()  # the C's own float32 derived constants, given to both
    states, inputs = _random_cases(spec, N_CASES, seed=7)
    c = sil.batch(states, inputs).astype(np.float64)
    u, kappa, nxt, u_unc, est = _casadi(fns, states, inputs, derived)

    step_ops = sx_ops.from_function(fns.step)
    exact_in = [states.T.astype(float)] + [inputs[:, i][None, :].astype(float) for i in range(5)]
    exact_in.append(np.tile(derived[:, None], (1, N_CASES)))
    values, bounds, flips = float_c.rounding_error_bound(step_ops, exact_in)
    assert not flips.any()
    b_u, b_next, b_unc, b_est = bounds[0][0], bounds[1], bounds[2][0], bounds[3]

    du = np.abs(c[:, 0] - u)
    assert np.all(du <= b_u), f"max excess {np.max(du - b_u)}"
    assert np.all(b_u <= 1e-5 + 1e-5 * np.abs(u)), f"bound exceeds the tolerance: {b_u.max()}"
    assert np.all(np.abs(c[:, 1] - u_unc) <= b_unc)
    for i in range(3):
        assert np.all(np.abs(c[:, 3 + i] - est[i]) <= b_est[i]), f"estimate {i}"
        assert np.all(np.abs(c[:, 6 + i] - nxt[i]) <= b_next[i]), f"state_next {i}"

    # the saturation decision: the same, except within the bound of the pre-clamp torque
    kw, lo, hi = (derived[fns.controller.derived_names.index(n)] for n in ("law_kappa_w", "u_lo", "u_hi"))
    pre = kw * u_unc
    sat_py = (pre >= hi) | (pre <= lo)
    sat_c = (c[:, 0] >= np.float32(hi)) | (c[:, 0] <= np.float32(lo))
    near = np.minimum(np.abs(pre - hi), np.abs(pre - lo)) <= abs(kw) * b_unc + 1e-12
    assert np.all((sat_py == sat_c) | near)
    assert 0.05 < sat_py.mean() < 0.999  # both regimes are exercised

    # kappa of eq. 22 from the C's u and u_unc, bounded through its own op list
    kappa_ops = sx_ops.from_function(fns.kappa)
    kv, kb, kflips = float_c.rounding_error_bound(
        kappa_ops, [u[None, :], u_unc[None, :], exact_in[-1]], [b_u[None, :], b_unc[None, :], None])
    ok = ~kflips
    assert ok.mean() > 0.999
    assert np.all(np.abs(c[ok, 2] - kappa[ok]) <= kb[0][0][ok])
    assert np.all((c[:, 2] >= -1e-6) & (c[:, 2] <= 1.0 + 1e-6))


@pytest.mark.parametrize("spec_name", ["lever_arm", "damped_pendulum"])
def test_end_to_end_against_float64_tunables_meets_the_issue_tolerance(spec_name):
    spec = load_spec(spec_name)
    fns = gen.emitted_functions(spec)
    sil = SilController(spec)
    states, inputs = _random_cases(spec, N_CASES, seed=11)
    c = sil.batch(states, inputs).astype(np.float64)
    u, *_ = _casadi(fns, states, inputs, fns.controller.derived_values())
    assert np.all(np.abs(c[:, 0] - u) <= 1e-5 + 1e-5 * np.abs(u))


@pytest.mark.parametrize("config", CONFIGS[:6:2] + CONFIGS[6:7], ids=_id)
def test_derived_constants_match_casadi_within_the_float32_bound(config):
    spec_name, options = config
    spec = load_spec(spec_name)
    fns = gen.emitted_functions(spec, options)
    sil = SilController(spec, options=options)
    ops = sx_ops.from_function(fns.derived)
    rng = np.random.default_rng(5)
    names = ("prediction_time", "observer_eps", "control_weight", "sample_time", "torque_limit")
    for _ in range(200):
        for name in names:
            t = spec.tunable(name)
            sil.set_parameter(name, float(np.float32(rng.uniform(t.min, t.max))))
        tun = np.array([sil.params[i] for i in range(len(spec.tunables))], dtype=np.float64)  # the float32 values
        exact = np.array(fns.derived(tun)).ravel()
        _, (bound,), _ = float_c.rounding_error_bound(ops, [tun])
        assert np.all(np.abs(sil.derived_values() - exact) <= bound)
