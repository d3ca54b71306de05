"""Benchmark: NMPC (appendix 1) against the closed-form law, measured side by side in one run.

The paper reports 1.75 s vs 72.8 s (fig. 5) for the whole simulation. We time the controllers
themselves (the same plant integration is shared) per step and per scenario, for each NMPC
solver, and report ratios, which mean something across machines where seconds do not.
"""

from __future__ import annotations

import time

import numpy as np

from kappa.codegen.specs import load_spec
from kappa.sim.baselines import NMPC
from kappa.sim.disturbances import NoDisturbance
from kappa.sim.interfaces import Measurement
from kappa.sim.kappa_controller import KappaController
from kappa.sim.plant import PlantModel
from kappa.sim.references import make_reference
from kappa.sim.scenarios import EXACT_MODEL
from kappa.sim.sensors import SensorSuite
from kappa.sim.simulate import simulate

SAMPLE_TIME_S = 0.01  # the NMPC comparison's sample time (figs 5-6)
SOLVERS = ("sqpmethod", "ipopt")


def _median_step_time(controller, reference, steps: int) -> float:
    """Median wall time [s] of one controller.step on a moving reference from rest."""
    times = []
    controller.reset(Measurement(0.0, 0.0, 0.0), reference.sample(0.0))
    for k in range(steps):
        t = k * controller.sample_time
        ref = reference.sample(t)
        meas = Measurement(t, 0.9 * ref.r, 0.9 * ref.rd)
        start = time.perf_counter()
        controller.step(meas, ref)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def nmpc_benchmark(quick: bool = False) -> dict:
    """{"nmpc": {...}}: per-step and whole-scenario times of kappa and NMPC, and their ratios."""
    spec = load_spec()
    tunables = {"sample_time": SAMPLE_TIME_S}
    duration = 2.0 if quick else 10.0
    reference = make_reference("time_varying")
    kappa = KappaController(spec, tunables, EXACT_MODEL, label="kappa")
    out: dict[str, float | str] = {"sample_time_s": SAMPLE_TIME_S, "scenario": "fig5", "duration_s": duration}
    steps = 100 if quick else 500
    out["kappa_step_s"] = _median_step_time(kappa, reference, steps)

    def scenario_time(controller) -> float:
        trace = simulate(controller, PlantModel(spec), reference, duration, SensorSuite.exact(), NoDisturbance())
        return trace.wall_time_s

    out["kappa_scenario_s"] = scenario_time(KappaController(spec, tunables, EXACT_MODEL))
    for solver in SOLVERS:
        out[f"{solver}_step_s"] = _median_step_time(NMPC(spec, reference, tunables, solver=solver), reference, steps)
        out[f"{solver}_scenario_s"] = scenario_time(NMPC(spec, reference, tunables, solver=solver))
        out[f"{solver}_per_step_ratio"] = out[f"{solver}_step_s"] / out["kappa_step_s"]
        out[f"{solver}_scenario_ratio"] = out[f"{solver}_scenario_s"] / out["kappa_scenario_s"]
    # headline: the paper's NMPC used a general NLP solver; ipopt is the like-for-like one
    out["per_step_ratio"] = out["ipopt_per_step_ratio"]
    out["scenario_ratio"] = out["ipopt_scenario_ratio"]
    out["paper_scenario_ratio"] = 72.8 / 1.75
    return {"nmpc": out}
