"""The fixed-point bench's inputs as int_model feeds, for running steps off the target (no tests here).

`bench_cases(build)` gives the cases host.bench_avr.fixed_benchmark runs on the emulated ATmega328P
(host.bench_cases makes them): the recorded samples of the float bench (recorded_inputs) in sequence from
kappa_state_init's state, the check cases (box corners first) and the random draws of each
parameter set, every case with its integer state, q inputs and derived constants (quantised in
Python at the defaults or at the set's tunables; the bench's come from the AVR's float
setter, which may differ in the last bit: the same integers go to everything compared here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kappa.codegen.fixed.backend import SIGNALS, derived_formats, saturation_box


@dataclass
class BenchCases:
    """feed: int_model inputs (port -> (N,) integers); kind: "recorded", "check" or "random"
    per case; derived_set: the parameter set of each case (0: the defaults, k: the bench's
    k-th set); sets: the derived integers of each parameter set."""

    feed: dict
    kind: np.ndarray
    derived_set: np.ndarray
    sets: list[list[int]]

    def subset(self, rows) -> "BenchCases":
        rows = np.asarray(rows)
        return BenchCases({k: v[rows] for k, v in self.feed.items()}, self.kind[rows], self.derived_set[rows], self.sets)

    def __len__(self) -> int:
        return len(self.kind)


def derived_at(build, values: dict | None = None) -> list[int]:
    """The derived constants at tunables `values` (None: the defaults), quantised; a value that
    float32 rounding put just outside its tunable's range is taken at the range's end."""
    design = build.design
    fmts = derived_formats(design, design.chosen.program)
    if values is not None:
        values = {k: min(max(v, design.spec.tunable(k).min), design.spec.tunable(k).max) for k, v in values.items()}
    return [fmt.quantise(float(x)) for x, fmt in zip(design.controller.derived_values(values), fmts)]


def initial_state(build, y0: float) -> list[int]:
    """kappa_state_init on the AVR: the initial estimate quantised, clamped to the saturation box."""
    design = build.design
    program = design.chosen.program
    init = design.controller.initial_state(float(np.float32(y0)))
    out = []
    for e, f in enumerate(program.state_formats):
        lo_q, hi_q = saturation_box(design, program, e)
        v = float(np.float32(init[e])) * 2.0**f.f
        q = math.floor(v + 0.5) if v >= 0 else -math.floor(-v + 0.5)
        out.append(min(max(q, lo_q), hi_q))
    return out


def bench_cases(build, checks: int | None = None, random_per_set: int | None = None) -> BenchCases:
    """The bench's cases (see the module docstring); checks / random_per_set: fewer of those."""
    from kappa.host import bench_cases as bench
    from kappa.host.bench_avr import _bench_files

    design = build.design
    spec = design.spec
    program = design.chosen.program
    checks = bench.CHECKS if checks is None else checks
    random_per_set = bench.RANDOM_CASES if random_per_set is None else random_per_set
    _, recorded = _bench_files(build, bench.CHECKS)
    default = derived_at(build)
    sequence = bench.model_sequence(build, np.array(initial_state(build, recorded["inputs_f"][0][0])),
                                    recorded["q_rows"], np.array(default))
    seq_states = np.vstack([initial_state(build, recorded["inputs_f"][0][0]), sequence[:-1, 5:8]])
    names = [t.name for t in spec.tunables]
    sets = [default] + [derived_at(build, {names[i]: v for i, v in row}) for row in bench.parameter_sets(spec)]
    n_sets = len(sets) - 1
    rand_states, rand_inputs = bench.random_draws(build, n_sets, bench.RANDOM_CASES)
    keep = np.concatenate([np.arange(k * bench.RANDOM_CASES, k * bench.RANDOM_CASES + random_per_set)
                           for k in range(n_sets)])
    states = np.vstack([seq_states, recorded["states"][:checks], rand_states[keep]])
    inputs = np.vstack([recorded["q_rows"], recorded["inputs_q_check"][:checks], rand_inputs[keep]])
    derived_set = np.concatenate([np.zeros(len(seq_states) + checks, dtype=int),
                                  np.repeat(np.arange(1, n_sets + 1), random_per_set)])
    kind = np.array(["recorded"] * len(seq_states) + ["check"] * checks + ["random"] * len(keep))
    feed = {(design.port["state"], e): states[:, e].astype(np.int64) for e in range(3)}
    feed.update({(design.port[n], 0): inputs[:, j].astype(np.int64) for j, n in enumerate(SIGNALS)})
    table = np.array(sets, dtype=np.int64)
    feed.update({(design.port["derived"], e): table[derived_set, e] for e in range(table.shape[1])})
    return BenchCases({k: v for k, v in feed.items() if k in program.input_formats}, kind, derived_set, sets)
