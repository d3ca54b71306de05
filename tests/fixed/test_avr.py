"""The fixed-point step on the emulated ATmega328P (simavr): cycles, and bit-exactness on target.

firmware/bench_fixed runs kappa_step_q (ESO update + law + clamp, integer API) on the float
bench's recorded inputs and on random check cases over the whole box; its integer results must
equal the Python model's (the AVR build uses the inline MULS/MULSU products and the unrolled
shifts, which the host build does not). Cycle counts are exact simavr cycles (avr-gcc -Os).
"""

import numpy as np
import pytest

from kappa.host.bench_avr import fixed_benchmark
from kappa.host.bench_report import TARGET_FRACTION_OF_FLOAT, TARGET_STEP_CYCLES, bench_section
from kappa.host import emulator

pytestmark = pytest.mark.avr


@pytest.fixture(scope="module")
def section(spec):
    # worst cases over a small search only (the full one is kappa bench's)
    return bench_section(spec, experiments=(), search={"restarts": 60, "rounds": 2, "elite": 5, "children": 10})


def test_avr_results_equal_the_integer_model(section):
    assert section["fixed_avr_values_compared"] >= 8 * (300 + 3 * 1500)   # + the random cases
    assert section["fixed_avr_vs_model_mismatches"] == 0


def test_avr_derived_constants_are_within_the_setter_bound(spec):
    """The AVR's own float setter (avr-libc) quantises within the error the analysis allows."""
    from kappa.codegen.fixed.backend import derived_formats
    from kappa.codegen.fixed.backend import cached_build

    r = fixed_benchmark(spec)
    design = cached_build(spec).design
    fmts = derived_formats(design, design.chosen.program)
    exact = np.array(design.controller.derived([float(np.float32(t.default)) for t in spec.tunables])).ravel()
    _, f32 = design.derived_ranges
    for e, (q, fmt) in enumerate(zip(r["derived"], fmts)):
        allowed = f32[e][design.default_box] + fmt.lsb  # float32 setter + rounding (+ the bound clamp)
        assert abs(q * fmt.lsb - exact[e]) <= allowed, design.controller.derived_names[e]


def test_fixed_step_cycles_are_reported_and_below_the_float_step(section):
    assert section["fixed_step_cycles"]["max"] > 0
    assert section["fixed_step_cycles_min"] <= section["fixed_step_cycles"]["max"]
    assert section["fixed_to_float"] < 0.5  # well below the float step (regression guard)
    assert section["fixed_float_api_step_cycles"] > section["fixed_step_cycles"]["max"]


def test_innovation_limit_buys_16_bit_observer_products(section, spec):
    """The default ESO's innovation is proven in +-0.05 rad, so its three gains act through
    16 x 16 products; the paper's unclamped ESO (innovation over two position boxes) needs
    wider ones and more cycles, at a similar bound at the defaults."""
    from kappa.codegen.controller import ControllerOptions
    from kappa.codegen.fixed.backend import cached_build

    limited = cached_build(spec).report["products"]
    paper = cached_build(spec, ControllerOptions(innovation_limit=None)).report["products"]
    assert limited["m16"] >= 6 and paper["m16"] <= 2, (limited, paper)
    assert section["fixed_step_cycles"]["max"] < 0.85 * section["fixed_step_cycles_without_innovation_limit"]
    assert section["fixed_u_bound_default_without_innovation_limit"] <= 0.01 * spec.input_bounds[1]


def test_step_profile_accounts_for_the_step(section):
    """The per-section cycles (markers after the entry and after each store) add up to the
    step's mean: each marker pins the code order around it, allowed 3 %."""
    sections = section["fixed_step_sections"]
    assert sections[0]["section"] == "call and entry" and sections[-1]["section"] == "return"
    assert {"until q->out.u", "until q->s.x1"} <= {r["section"] for r in sections}
    assert all(r["cycles"] > 0 for r in sections), sections   # every marker is in the code that runs
    total = sum(r["cycles"] for r in sections)
    assert section["fixed_step_cycles_mean"] <= total <= 1.03 * section["fixed_step_cycles_mean"]


def test_fixed_step_is_at_most_a_quarter_of_the_float_step(section):
    """The issue's ratio, maxima over the same recorded inputs (exact cycles)."""
    assert section["fixed_to_float"] <= TARGET_FRACTION_OF_FLOAT


def test_a_looser_budget_buys_cycles(section):
    """The torque budget is what the formats trade for cycles: designed for 20 times the budget
    (no drift or range budget) the step is faster and its bound larger, and still bit-exact
    (measured 483 cycles against 590, |u - u_real| <= 0.16 N m against 0.0081)."""
    assert section["fixed_loose_budget_mismatches"] == 0
    assert section["fixed_step_cycles_at_loose_budget"] < section["fixed_step_cycles"]["max"]
    assert section["fixed_u_bound_default_at_loose_budget"] > 10 * section["fixed_u_bound_default"]


def test_fixed_step_meets_the_issue_cycle_target(section):
    """The issue's 600 cycles for the full step (ESO update + law + clamp, call and return
    included), the maximum over the bench's recorded inputs at the default configuration:
    exact simavr cycles, so no tolerance (590 when this was written, 586 with all three ESO
    states inside their boxes). Not every path runs on those inputs: the longest one at the
    defaults, all three states saturating in one step, is reported beside it
    (`fixed_step_path_cycles`, counted by avr_peephole.path_cycles: 573 to 592 for the
    function, 6 more with the bench's call, so 598 at most; the recorded run saturates x3
    alone). The emulator agrees with that count: the call's cycles (min - shortest path, at
    least the true ones) bring the longest path above every measured step, and that path
    meets the target too."""
    assert section["fixed_step_cycles"]["max"] <= TARGET_STEP_CYCLES["fixed"]
    shortest, longest = section["fixed_step_path_cycles"]
    call = section["fixed_step_cycles_min"] - shortest
    assert 0 <= call <= 12   # CALL (4), RET's return is in the path; argument moves
    assert section["fixed_step_cycles"]["max"] <= longest + call
    assert longest + call <= TARGET_STEP_CYCLES["fixed"]   # every path at the defaults, inputs or not
