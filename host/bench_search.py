"""A search for the step's worst case: the (ESO state, inputs) inside the declared ranges that
make the controller step take the most cycles on the emulated ATmega328P.

The cost of a soft-float step depends on its operands (normalisation after a cancelling sum,
the subnormal and exact-difference paths, the saturating branches of the fixed step), so the
recorded closed loops of host.bench_cases say what a loop did, not what it can do. The search
needs no model of the code: it asks the target, a batch of cases per harness run, for exact
cycle counts (host.bench_avr streams the cases) and climbs them.

Hand-written because the objective is an exact integer count with plateaus and no gradient, over
a box of 8 values evaluated a few thousand at a time: random restarts, then rounds of mutations
of the best cases so far (one coordinate moved by a log-uniform fraction of its range, a measured
value moved to within a few ulp of the estimate it is compared with, where soft-float sums
cancel, or a fresh random point), keeping the best. optuna or cmaes would spend their budget on
the model; this spends it on the chip. The search never sees the recorded cases, so that its
maximum being at least theirs (tests/host/test_bench_worst.py) is a finding, not a tautology.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["SearchResult", "declared_box", "search_worst_case"]

#: (measured input column, state column) pairs the step subtracts: y - xh1, gyro - xh2, r - xh1,
#: rd - xh2 (case columns: 0-2 state, 3-7 y, gyro, r, rd, rdd)
CANCELLING_PAIRS = ((3, 0), (4, 1), (5, 0), (6, 1))


@dataclass
class SearchResult:
    cases: np.ndarray    # (N, 8) every case evaluated: state xh1-3, y, gyro, r, rd, rdd
    cycles: np.ndarray   # (N,) exact step cycles of each
    rounds: int

    @property
    def best(self) -> int:
        return int(np.argmax(self.cycles))


def declared_box(spec, options=None) -> tuple[np.ndarray, np.ndarray]:
    """[lo], [hi] (8,) of the ESO state (3) and the inputs (5) in SI units: the ranges the
    fixed-point design is proved over (the spec's declared signal ranges and the ESO box the
    design derives from them), the same box for both numerics."""
    from kappa.codegen.fixed.backend import cached_build, signal_formats
    from kappa.host.bench_cases import SIGNALS, random_boxes

    build = cached_build(spec, options)
    program = build.design.chosen.program
    lo_q, hi_q = random_boxes(build)
    sfmt = signal_formats(build.design, program)
    fracs = [f.f for f in program.state_formats] + [sfmt[n].f for n in SIGNALS]
    scale = np.array([2.0 ** -f for f in fracs])
    return np.array(lo_q) * scale, np.array(hi_q) * scale


def search_worst_case(evaluate: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, *,
                      restarts: int = 400, rounds: int = 8, elite: int = 16, children: int = 40,
                      seed: int = 29) -> SearchResult:
    """Maximise evaluate(cases (N, 8)) -> cycles (N,) over the box [lo, hi]; see the module
    docstring. Cases are float32 (what the target reads)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    width = hi - lo

    def clip(x: np.ndarray) -> np.ndarray:
        return np.clip(x, lo, hi).astype(np.float32)

    cases = clip(lo + rng.random((restarts, len(lo))) * width)
    cycles = np.asarray(evaluate(cases), dtype=np.int64)
    for _ in range(rounds):
        parents = cases[np.argsort(-cycles, kind="stable")[:elite]]
        kids = np.repeat(parents, children, axis=0).astype(np.float64)
        kind = rng.integers(0, 4, len(kids))
        for k in range(len(kids)):
            if kind[k] <= 1:       # one (kind 0) or two coordinates moved by a log-uniform step
                for j in rng.choice(len(lo), 1 + kind[k], replace=False):
                    kids[k, j] += rng.choice((-1, 1)) * width[j] * 10.0 ** rng.uniform(-7, -0.5)
            elif kind[k] == 2:     # a measured value within a few ulp of the estimate it meets
                i, s = CANCELLING_PAIRS[rng.integers(len(CANCELLING_PAIRS))]
                v = np.float32(kids[k, s])
                kids[k, i] = float(np.nextafter(v, np.float32(np.inf) * rng.choice((-1, 1)),
                                                dtype=np.float32)) if rng.random() < 0.5 else \
                    float(v) * (1 + rng.choice((-1, 1)) * 10.0 ** rng.uniform(-7, -3))
            else:                  # a fresh restart
                kids[k] = lo + rng.random(len(lo)) * width
        kids = clip(kids)
        kid_cycles = np.asarray(evaluate(kids), dtype=np.int64)
        cases = np.concatenate([cases, kids])
        cycles = np.concatenate([cycles, kid_cycles])
    return SearchResult(cases, cycles, rounds)
