"""Every emitted variant of the AVR step, run on the host executor against the integer model.

For each shipped configuration (lever arm and damped pendulum, default and model-assisted law)
the variant search (codegen.fixed.avr_variants) ranks a few dozen emissions: each placement of
the saturations and of the returned value, with each number of saved register pairs, then the
searched orders. Each one runs on codegen.fixed.avr_exec (the AVR subset by the instruction set
manual) on the bench's cases: the 48 recorded samples in sequence, the 300 check cases (box
corners first) and the 4500 random draws of three parameter sets (two with kappa_w < 1, where
the product the defaults bypass runs). The results must equal codegen.fixed.int_model bit for
bit, and the code must keep avr-gcc's calling convention. No toolchain needed: whether the
executor agrees with simavr is tests/fixed/test_avr_variants_simavr.py.
"""

import numpy as np
import pytest

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed import avr_asm, int_model
from kappa.codegen.fixed.avr_exec import Q_ADDRESS, RAMEND, run_step
from kappa.codegen.fixed.backend import cached_build, derived_formats, state_aliases, step_layout
from kappa.codegen.specs import load_spec
from support.avr_cases import bench_cases

pytestmark = pytest.mark.slow

CONFIGS = [("lever_arm", False), ("lever_arm", True), ("damped_pendulum", False), ("damped_pendulum", True)]
#: registers avr-gcc's callee must give back as it found them (r1 must come back as 0)
CALLEE_SAVED = tuple(range(2, 18)) + (28, 29)


@pytest.fixture(scope="module", params=CONFIGS, ids=[f"{n}{'-model' if m else ''}" for n, m in CONFIGS])
def config(request):
    name, model = request.param
    build = cached_build(load_spec(name), ControllerOptions(model_assisted=model))
    design = build.design
    program = design.chosen.program
    layout = step_layout(design, program, derived_formats(design, program))
    variants = list(avr_asm.variants(program, layout, state_aliases(design)))
    cases = bench_cases(build)
    want, _ = int_model.run(program, cases.feed)   # (checks every container on these cases too)
    return build, layout, variants, cases, want


def test_the_search_keeps_one_of_its_variants_and_the_c_file_holds_it(config):
    build, layout, variants, cases, want = config
    shipped = tuple(build.context["step_asm_lines"])
    assert len(variants) >= 8
    assert shipped in {step.lines for _, step in variants}
    assert min(step.rank for _, step in variants) == min(s.rank for _, s in variants if s.lines == shipped)


def test_every_variant_equals_the_integer_model_and_keeps_the_abi(config):
    """Outputs (every field, every case) and the returned torque equal int_model's; the saved
    registers come back, r1 is zero, the stack is where it was, and nothing but the output
    fields was written; each case's cycles lie between the shortest and the longest path."""
    build, layout, variants, cases, want = config
    output_bytes = {Q_ADDRESS + offset + k for base, offset, nbytes in layout.outputs.values() for k in range(nbytes)}
    u_port = next(p for p, (base, offset, _) in layout.outputs.items() if (base, offset) == ("out", layout.returns[0]))
    for what, step in variants:
        run = run_step(step, layout, cases.feed)
        for port, values in want.items():
            bad = np.flatnonzero(run.outputs[port] != values)
            assert bad.size == 0, (what, port, bad[:5], cases.kind[bad[:5]])
        assert np.array_equal(run.returned, want[u_port]), what
        m = run.machine
        assert not m.r[1].any(), what
        saved = list(CALLEE_SAVED)
        assert np.array_equal(m.r[saved], run.registers_at_call[saved]), what
        assert np.all(m.sp == RAMEND), what
        assert set(np.flatnonzero(m.written)) <= output_bytes, what
        shortest, longest = step.path_cycles(assume_one=False)
        assert shortest <= run.cycles.min() and run.cycles.max() <= longest, (what, shortest, longest)


def test_the_defaults_never_run_longer_than_the_ranked_worst_case(config):
    """At the default tunables kappa_w = 1: every case's cycles are at most the longest path
    with the unit factors at 1 (`AsmStep.rank`'s count), and some case of the bench's reaches
    within 10 cycles of it (the recorded run saturates one state at a time, the longest path
    all three)."""
    build, layout, variants, cases, want = config
    at_defaults = cases.derived_set == 0
    for what, step in variants:
        run = run_step(step, layout, cases.subset(np.flatnonzero(at_defaults)).feed)
        longest = step.path_cycles(assume_one=True)[1]
        assert run.cycles.max() <= longest, what
        assert run.cycles.max() >= longest - 10, (what, run.cycles.max(), longest)


def test_the_text_reads_back_into_the_same_instructions(config):
    """What goes into the C file (avr_ir.render) reads back (avr_ir.parse) into the same
    instructions, the unit factor's branch marked again: the bench's path count from a
    generated file's lines (host.bench_avr.step_path_cycles) is the step's own."""
    from kappa.codegen.fixed.avr_ir import Ins, parse, render_all
    from kappa.codegen.fixed.avr_peephole import path_cycles

    build, layout, variants, cases, want = config
    for what, step in variants:
        items = parse(step.lines)
        assert render_all(items) == step.lines, what
        assert [x for x in items if isinstance(x, Ins)] == step.instructions, what
        assert path_cycles(items, assume_one=True) == step.path_cycles(assume_one=True), what
