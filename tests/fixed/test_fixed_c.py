"""Generated fixed-point C vs the bit-exact Python integer model (codegen.fixed.int_model).

The C is built for the host with gcc -std=c99 -Wall -Wextra -Werror -pedantic (host.sil)
and run on 10^5 random integer cases (states in the ESO box, inputs in their declared ranges,
derived constants quantised by the C's own setter for random tunables, box corners included):
every integer result must equal the model's. The model also checks every container (no
overflow) on the same cases.
"""

import numpy as np
import pytest

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed import int_model
from kappa.host.bench_cases import to_q
from kappa.codegen.fixed.backend import derived_formats, derived_signs, saturation_box
from kappa.codegen.fixed.design import FixedOptions
from kappa.codegen.fixed.program import unit_q
from kappa.host.sil import FixedLibrary
from kappa.codegen.fixed.backend import cached_build
from kappa.codegen.host_library import CFLAGS
from support.fixed import build_and_library, model_outputs, random_cases, random_tunables, scales, signal_scales

N_CASES = 100_000


@pytest.fixture(scope="module")
def built(spec):
    build = cached_build(spec)
    return build, FixedLibrary(build)


def test_host_build_is_strict_c99():
    for flag in ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"):
        assert flag in CFLAGS


def test_c_equals_the_integer_model_on_1e5_cases(built):
    build, lib = built
    rng = np.random.default_rng(20240601)
    tunables = random_tunables(build.design, 96, rng)
    derived = lib.derived_of(tunables)
    states, inputs = random_cases(build, N_CASES, rng)
    which = rng.integers(0, len(tunables), N_CASES)
    c_out = lib.batch(states, inputs, derived[which])
    model = model_outputs(build, states, inputs, derived[which])  # raises OverflowFound on overflow
    mismatches = int(np.sum(c_out != model))
    assert mismatches == 0, f"{mismatches} integer results differ between C and model"
    assert c_out.shape == (N_CASES, 8)


def test_every_container_holds_at_the_corners(built):
    """All 2^8 corners of (state, y, r, rd, rdd) at the extreme tunables: no overflow (model check)."""
    build, lib = built
    design = build.design
    rng = np.random.default_rng(5)
    tunables = random_tunables(design, 33, rng)  # default + the 2^5 tunable corners
    derived = lib.derived_of(tunables)
    states, inputs = random_cases(build, 4096, rng, corner_fraction=1.0)
    for d in derived:
        outs = model_outputs(build, states, inputs, d)  # the model raises if a container overflows
        assert np.array_equal(outs, lib.batch(states, inputs, d))


@pytest.mark.parametrize("options", [ControllerOptions(), ControllerOptions(innovation_limit=None)],
                         ids=lambda o: o.label)
def test_torque_limit_holds_for_every_limit_in_range(spec, options):
    """|u| <= torque_limit for limits across [0, max] (the setter rounds u_lo and u_hi toward
    zero, to whole LSBs of the torque output), and the clamp still reaches within one output LSB
    of the limit: it is not bought by a looser bound."""
    build, lib = build_and_library(spec, options)
    design = build.design
    names = design.controller.tunable_names
    rng = np.random.default_rng(21)
    limit = spec.tunable("torque_limit")
    limits = np.concatenate([[limit.min, limit.max, 0.1, 0.3, 1e-4], rng.uniform(limit.min, limit.max, 59)])
    tunables = np.array([[spec.tunable(t).default for t in names]] * len(limits))  # the law's defaults
    tunables[:, names.index("torque_limit")] = limits.astype(np.float32)
    derived = lib.derived_of(tunables)
    states, inputs = random_cases(build, 2000, rng, corner_fraction=0.5)
    lsb_u = scales(build)[0]
    for lim, d in zip(tunables[:, names.index("torque_limit")], derived):
        u = lib.batch(states, inputs, d)[:, 0] * lsb_u  # exact: integers times a power of two
        assert np.max(np.abs(u)) <= lim, f"torque_limit {lim!r}: |u| reaches {np.max(np.abs(u))!r}"
        assert np.max(u) > lim - lsb_u and np.min(u) < -lim + lsb_u, lim


def test_overflow_found_is_raised_outside_the_box(built):
    build, _ = built
    design = build.design
    program = design.chosen.program
    rng = np.random.default_rng(5)
    feed = {}
    for port, fmt in program.input_formats.items():
        # +-qmax: far outside the declared ranges and derived values (all at +qmax happens to
        # fit, so 256 sign patterns)
        feed[port] = rng.choice([-fmt.qmax, fmt.qmax], size=256)
    with pytest.raises(int_model.OverflowFound, match="node"):
        int_model.run(program, feed)


def test_float_api_rounds_inputs_as_documented(built):
    """kappa_step (float) = kappa_step_q on the inputs rounded half away from zero (exactly, as
    the model's to_q, also just below a tie) and clamped."""
    import ctypes

    build, lib = built
    design = build.design
    rng = np.random.default_rng(11)
    sig = {s["name"]: s for s in build.context["signals"]}
    names = ("y", "gyro", "r", "rd", "rdd")
    scale = signal_scales(build)
    params, derived = lib.new(0), lib.new(1)
    lib.lib.kappa_params_init(params, derived)
    d = np.zeros(lib.n_derived, dtype=np.int32)
    lib.lib.kappa_fx_derived_get(derived, d.ctypes.data)
    # ties and the float32 just below a tie (0.5 - 2^-25 LSB: v + 0.5f would round it up to 1)
    edges = [np.float32(0.5) - np.float32(2.0**-25), 0.5, 1.5, -0.5, -(np.float32(0.5) - np.float32(2.0**-25)), 2.5]
    for k in range(50 + len(edges)):
        x = np.array([rng.uniform(1.2 * sig[n]["lo_q"], 1.2 * sig[n]["hi_q"]) * scale[j] for j, n in enumerate(names)],
                     dtype=np.float32)
        if k >= 50:
            x[:] = np.float32(edges[k - 50]) * scale.astype(np.float32)  # every input at that many LSBs
        q = np.array([to_q(x[j:j + 1], int(round(-np.log2(scale[j]))), sig[n]["lo_q"], sig[n]["hi_q"])[0]
                      for j, n in enumerate(names)])
        state = lib.new(2)
        lib.lib.kappa_state_init(state, ctypes.c_float(float(x[0])))
        s = np.zeros(3, dtype=np.int32)
        lib.lib.kappa_fx_state_get(state, s.ctypes.data)
        inp = (ctypes.c_float * 5)(*x.tolist())
        out = (ctypes.c_float * 5)()
        u = lib.lib.kappa_step(state, derived, inp, out)
        expect = model_outputs(build, s.reshape(1, 3), q.reshape(1, 5), d)[0]
        lsb_u = 2.0 ** -design.chosen.program.nodes[design.u_node(design.chosen.program)].fmt.f
        assert u == pytest.approx(expect[0] * lsb_u, abs=0.0), (x, q)


def test_non_finite_input_gives_zero_torque_and_no_update(built):
    import ctypes

    build, lib = built
    params, derived, state = lib.new(0), lib.new(1), lib.new(2)
    lib.lib.kappa_params_init(params, derived)
    lib.lib.kappa_state_init(state, ctypes.c_float(0.5))
    before = np.zeros(3, dtype=np.int32)
    lib.lib.kappa_fx_state_get(state, before.ctypes.data)
    inp = (ctypes.c_float * 5)(float("nan"), 0.0, 0.0, 0.0, 0.0)
    out = (ctypes.c_float * 5)()
    assert lib.lib.kappa_step(state, derived, inp, out) == 0.0
    after = np.zeros(3, dtype=np.int32)
    lib.lib.kappa_fx_state_get(state, after.ctypes.data)
    assert np.array_equal(before, after)


def test_state_init_clamps_to_the_box_the_step_saturates_to(built):
    """kappa_state_init at a first measurement beyond the lever arm's x1 saturation box
    (+-3.875 rad, inside the declared +-3.93) starts at that box's edge, as the step would store
    it; inside the box it starts at the measurement (rounded to Q3.28)."""
    import ctypes

    build, lib = built
    program = build.design.chosen.program
    lo_q, hi_q = saturation_box(build.design, program, 0)
    f = program.state_formats[0].f
    assert hi_q * 2.0**-f < 3.9 < build.design.state_ranges[0][1]
    state = lib.new(2)
    got = np.zeros(3, dtype=np.int32)
    for y0, want in ((3.9, hi_q), (-3.9, lo_q), (1.25, round(1.25 * 2**f))):
        lib.lib.kappa_state_init(state, ctypes.c_float(y0))
        lib.lib.kappa_fx_state_get(state, got.ctypes.data)
        assert got[0] == want, y0


@pytest.mark.parametrize("spec_name,options", [
    ("lever_arm", ControllerOptions(model_assisted=True)),
    ("lever_arm", ControllerOptions(discretisation="euler", velocity_source="gyro")),
    ("lever_arm", ControllerOptions(discretisation="zoh")),
    ("damped_pendulum", ControllerOptions(model_assisted=True)),
], ids=lambda x: x if isinstance(x, str) else x.label)
def test_other_options_and_specs_are_bit_exact_too(spec_name, options):
    """The cos table (model-assisted lever arm), sin and tanh tables (model-assisted pendulum),
    the Euler and ZOH observers: all-32-bit designs (quick to analyse), C == model."""
    from kappa.codegen.specs import load_spec

    spec = load_spec(spec_name)
    fixed = FixedOptions(greedy=False, align=False, splits={"prediction_time": 3, "observer_eps": 3,
                                                           "sample_time": 3, "control_weight": 2})
    build = cached_build(spec, options, fixed)
    lib = FixedLibrary(build)
    rng = np.random.default_rng(2)
    tunables = random_tunables(build.design, 16, rng)
    derived = lib.derived_of(tunables)
    states, inputs = random_cases(build, 20_000, rng)
    which = rng.integers(0, len(tunables), len(states))
    assert np.array_equal(lib.batch(states, inputs, derived[which]),
                          model_outputs(build, states, inputs, derived[which]))


@pytest.mark.parametrize("result_magnitude, trick", [(2.0**30 / 2**25, False), (2.0**26 / 2**25, True)])
def test_left_result_shift_uses_the_byte_trick_only_with_room_in_the_result(spec, result_magnitude, trick):
    """x << 5 as (x << 8) >> 3 on the AVR needs 3 spare bits in the shifted result, not in x:
    a result near 2^30 must get the plain 5-bit shift (its x << 8 would overflow int32)."""
    from kappa.codegen.fixed import fixed_c
    from kappa.codegen.fixed.formats import Fmt
    from kappa.codegen.fixed.program import FNode

    program = cached_build(spec).design.chosen.program
    node = FNode(kind="add", fmt=Fmt(32, 25), args=(0, 0), work=32, work_f=20, post=5, mag=result_magnitude)
    e = fixed_c._Emitter(program, {}, avr_asm=True)
    e.result(0, node, "x")
    assert ("kappa_shl32_5h" in e.shift_helpers) == trick
    assert ("kappa_shl32_5" in e.shift_helpers) == (not trick)


def _float32_cases(rng: np.random.Generator, frac: int, lo_q: int, hi_q: int, n: int) -> np.ndarray:
    """Floats for one input: its range and beyond, exact ties k + 1/2 of its LSB, its bounds and
    their neighbours, 0, -0, subnormals, huge values and random finite bit patterns."""
    lsb = 2.0 ** -frac
    k = rng.integers(lo_q - 10, hi_q + 10, n)
    ties = (k + 0.5) * lsb
    edges = np.array([lo_q, hi_q, lo_q - 1, hi_q + 1, lo_q + 0.5, hi_q - 0.5, 0.5, -0.5, 1.5, -1.5]) * lsb
    bits = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32).view(np.float32)
    special = np.array([0.0, -0.0, 1e-45, -1e-45, 1e-39, 1e-30, 1e30, -1e30, 3.4e38, -3.4e38, 2.0**15, -(2.0**15)])
    x = np.concatenate([rng.uniform(2 * lo_q, 2 * hi_q, n) * lsb, ties, edges, special,
                        bits[np.isfinite(bits)]]).astype(np.float32)
    return np.concatenate([x, np.nextafter(x, np.float32(np.inf)), np.nextafter(x, np.float32(-np.inf))])


@pytest.mark.slow
def test_float_api_conversions_are_exact(built):
    """kappa_input_to_q rounds x 2^frac half away from zero and clamps to the declared range
    (to_q, computed in float64, where it is exact); kappa_output_from_q is q 2^-frac rounded to
    float32 once (numpy's int -> float32 cast, then an exact power-of-two scaling). Both from the
    float's bits in the C, so compared bit for bit: zero mismatches."""
    build, lib = built
    rng = np.random.default_rng(314)
    formats = {f["macro"]: f["frac"] for f in build.context["formats"]}
    signals = build.context["signals"]
    for column, sig in enumerate(signals):
        if sig["name"] == "gyro":
            continue  # not read by this controller: always 0
        frac = formats[sig["macro"]]
        x = _float32_cases(rng, frac, sig["lo_q"], sig["hi_q"], 20_000)
        rows = np.zeros((len(x), 5), dtype=np.float32)
        rows[:, column] = x
        ok, q = lib.inputs_to_q(rows)
        assert ok.all()
        want = to_q(x, frac, sig["lo_q"], sig["hi_q"])
        mismatches = np.flatnonzero(q[:, column] != want)
        assert mismatches.size == 0, f"{sig['name']}: {x[mismatches[:5]]} -> {q[mismatches[:5], column]}, not {want[mismatches[:5]]}"
    rows = np.zeros((1, 5), dtype=np.float32)
    rows[0, 0] = np.inf
    assert not lib.inputs_to_q(rows)[0][0]  # a non-finite input is refused, not converted

    outputs = build.context["outputs_q"]
    q = np.zeros((20_000, 5), dtype=np.int64)
    for e, o in enumerate(outputs):
        top = 2**15 if o["ctype"] == "int16_t" else 2**31
        q[:, e] = np.concatenate([[0, 1, -1, top - 1, -top], rng.integers(-top, top, len(q) - 5)])
    got = lib.outputs_from_q(q)
    for e, o in enumerate(outputs):
        frac = formats[f"KAPPA_Q_{o['field'].upper()}"]
        want = np.ldexp(q[:, e].astype(np.float32), -frac).astype(np.float32)
        assert np.array_equal(got[:, e].view(np.uint32), want.view(np.uint32)), o["field"]


def test_setter_gives_what_the_assembly_relies_on(built):
    """Beyond the formats the AVR step relies on two facts about the C setter's integers, here
    over 2000 random tunables with the box corners (and weights w near 0, where 1 / (1 + t)
    rounds to 1 in float): kappa_w (eq. 11) is never above its integer of 1, so the top byte
    alone tells 1 (the exactly-1 bypass), and u_lo <= 0 <= u_hi (eq. 21), so the torque's
    sign decides one side of its clamp (`derived_signs`)."""
    build, lib = built
    design = build.design
    rng = np.random.default_rng(7)
    tunables = random_tunables(design, 2000, rng)
    names = design.controller.tunable_names
    if "control_weight" in names:
        tunables[-100:, names.index("control_weight")] = np.float32(np.geomspace(1e-12, 1e-3, 100))
    derived = lib.derived_of(tunables)
    d = design.port["derived"]
    derived_names = design.controller.derived_names
    fmts = derived_formats(design, design.chosen.program)
    (unit,) = [e for (i, e) in design.unit_ports if i == d]
    one = unit_q(fmts[unit])
    assert derived_names[unit] == "law_kappa_w"
    assert derived[0, unit] == one and np.all(derived[:, unit] <= one) and np.any(derived[1:, unit] == one)
    lo, hi = derived_names.index("u_lo"), derived_names.index("u_hi")
    assert np.all(derived[:, lo] <= 0) and np.all(derived[:, hi] >= 0)
    assert np.any(derived[:, lo] == 0) and np.any(derived[:, hi] == 0)   # torque_limit = 0 at a corner
    signs = derived_signs(design, fmts)
    assert signs[(d, lo)] == -1 and signs[(d, hi)] == 1


def test_the_program_carries_the_controllers_names(built):
    """The fixed program's nodes take the op list's names (what the controller named), so the C
    and the assembly's comments say innovation, u_unc, x1_next ...: the nodes of the outputs u
    and u_unc, the innovation (y - xh1, before the clamp) and the stored ESO state are named,
    every name is unique, and the C step declares each computed node under its name."""
    build, _ = built
    design = build.design
    program = design.chosen.program
    names = [n.name for n in program.nodes]
    assert len(set(names)) == len(names)
    ou = design.out_port
    assert program.nodes[program.outputs[(ou["u"], 0)]].name == "u_constrained"
    assert program.nodes[program.outputs[(ou["u_unc"], 0)]].name == "u_unc"
    assert [program.nodes[program.outputs[(ou["state_next"], e)]].name for e in range(3)] == \
        ["x1_stored", "x2_stored", "x3_stored"]
    innovation = next(n for n in program.nodes if n.name == "innovation")
    assert innovation.kind == "sub" and {program.nodes[a].kind for a in innovation.args} == {"in", "state"}
    source = build.files["kappa_controller_fixed.c"]
    start = source.index("int16_t kappa_step_q(kappa_q_t *q, const kappa_derived_t *d)\n{")
    step = source[start:source.index("\n}\n", start)]
    for n in program.nodes:
        if n.kind in ("mul", "add", "sub", "fmin", "fmax", "sat"):
            assert f" {n.name} = " in step or f" {n.name};" in step, n.name
