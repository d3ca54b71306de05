"""The worst-case step benches (issue #29): streamed cases on the emulated chip, the closed loops
recorded from an experiment, and the cycle-maximising search. Cycle counts are exact."""

from __future__ import annotations

import numpy as np
import pytest

from kappa.codegen.specs import load_spec
from kappa.host import bench_avr
from kappa.host.bench_cases import experiment_cases, recorded_inputs
from kappa.host.bench_search import declared_box, search_worst_case
from kappa.host.sil import OUTPUT_COLUMNS, SilController

pytestmark = pytest.mark.avr


@pytest.fixture(scope="module")
def spec():
    return load_spec("lever_arm")


@pytest.fixture(scope="module")
def elf(spec):
    return bench_avr.stream_elf(spec)


def test_streamed_cases_match_the_sequence_bench_to_the_cycle(spec, elf):
    """Each case stepped from its own state gives the cycles of the same step in sequence
    (firmware/bench from its table) and, bit for bit, the SIL library's results."""
    inputs = recorded_inputs(spec)
    seq = SilController(spec).sequence(inputs)
    col = {c: i for i, c in enumerate(OUTPUT_COLUMNS)}
    nxt = seq[:, [col["next1"], col["next2"], col["next3"]]]
    states = np.vstack([np.zeros((1, 3), np.float32), nxt[:-1]])   # kappa_state_init(0) first
    run = bench_avr.stream_float(elf, states, inputs)
    table = bench_avr.bench(spec, None, "kappa", None, inputs)
    assert run.step_cycles.tolist() == table.step_cycles
    np.testing.assert_array_equal(run.results, np.concatenate([seq[:, [col["u"], col["u_unc"]]], nxt], axis=1))


def test_searched_worst_case_is_at_least_the_recorded_closed_loop(spec, elf):
    """The search, which never sees the recorded cases, finds a case inside the declared box at
    least as slow as the slowest of fig12's 10001 closed-loop steps (exact cycles: no tolerance)."""
    rec = experiment_cases("fig12")
    assert len(rec["states"]) == 10001
    recorded = bench_avr.stream_float(elf, rec["states"], rec["inputs"]).step_cycles
    lo, hi = declared_box(spec)
    inside = np.concatenate([rec["states"], rec["inputs"]], axis=1)
    found = search_worst_case(lambda x: bench_avr.stream_float(elf, x[:, :3], x[:, 3:]).step_cycles, lo, hi,
                              restarts=200, rounds=5, elite=10, children=24)
    assert np.all(found.cases >= lo.astype(np.float32)) and np.all(found.cases <= hi.astype(np.float32))
    assert found.cycles.max() >= recorded.max(), (found.cycles.max(), recorded.max())
    # the box is the declared one: the closed loop stays inside it (else "worst" is not comparable)
    assert np.mean(np.all((inside >= lo - 1e-6) & (inside <= hi + 1e-6), axis=1)) > 0.99


def test_fixed_streamed_cases_are_the_integer_model_and_the_search_reaches_the_closed_loop(spec):
    """The fixed step on fig12's cases (in its integers) gives codegen.fixed.int_model's results
    bit for bit; its own search (never seeing them) reaches their maximum, and no case, searched
    or recorded, takes longer than the step's longest path by the datasheet plus the call (the
    shortest path's measured surplus)."""
    from kappa.host.bench_cases import model_outputs

    elf, build = bench_avr.fixed_stream_elf(spec)
    rec = experiment_cases("fig12")
    states, inputs = bench_avr.fixed_cases_from_float(build, np.concatenate([rec["states"], rec["inputs"]], axis=1))
    run = bench_avr.stream_fixed(elf, states, inputs)
    derived = np.array(bench_avr.fixed_benchmark(spec, checks=8)["derived"], dtype=np.int64)
    np.testing.assert_array_equal(run.results, model_outputs(build, states, inputs, derived))
    lo, hi = declared_box(spec)
    found = search_worst_case(lambda x: bench_avr.stream_fixed(elf, *bench_avr.fixed_cases_from_float(build, x))
                              .step_cycles, lo, hi, restarts=150, rounds=3, elite=8, children=16)
    assert found.cycles.max() >= run.step_cycles.max(), (found.cycles.max(), run.step_cycles.max())
    shortest, longest = bench_avr.step_path_cycles(build)
    call = min(run.step_cycles.min(), found.cycles.min()) - shortest
    assert 0 <= call <= 12
    assert max(run.step_cycles.max(), found.cycles.max()) <= longest + call
