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
