"""The paper's experiments by name: `run_scenario("fig12")` -> runs, metrics and claims.

The scenarios are experiment files (sim/experiments/paper/fig3.toml ... fig13.toml, shipped as
package data); this module keeps the scenario API on top of `sim.experiment`: a name, the
shorthand overrides of the command line (h, eps, ts, duration) and a kappa back end, so the same
scenario runs the Python reference, the generated C (SIL) or the firmware on the emulated board
(PIL) without changing a line of the files.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.spec import PlantSpec
from kappa.sim.claims import FIG13_CONDITIONS  # noqa: F401  (re-exported: the conditions of fig13)
from kappa.sim.experiment import PAPER_DIR, load_experiment, paper_names
from kappa.sim.experiment_errors import ExperimentError
from kappa.sim.experiment_run import (  # noqa: F401  (re-exported names of the scenario API)
    ExperimentResult, KappaBackend, Run, python_backend, run_experiment,
)

ScenarioResult = ExperimentResult

#: Overrides a user may give on the command line, with what they set.
OVERRIDES = {
    "h": "prediction_time [s] of every controller",
    "eps": "observer_eps [s] of every controller",
    "ts": "sample_time [s]",
    "duration": "simulated time [s], 0 < duration <= 600",
}

#: The paper's 20 % error in the arm lengths: what the lever arm declares for r1 and r2.
UNCERTAINTY = 0.2

#: The model-assisted ESO with the gyro: with the exact model the ESO estimates ~0 and the law is
#: the paper's exact-model law of figs 4-6, while still running through the generated step.
EXACT_MODEL = ControllerOptions(model_assisted=True, velocity_source="gyro")


@dataclass(frozen=True)
class Scenario:
    name: str
    title: str
    plot: str = "runs"  # "runs" or "estimation"


def _scenario(name: str) -> Scenario:
    data = tomllib.loads((PAPER_DIR / f"{name}.toml").read_text())
    return Scenario(name, data.get("title", name), data.get("plot", "runs"))


SCENARIOS: dict[str, Scenario] = {name: _scenario(name) for name in paper_names()}


def run_scenario(
    name: str,
    overrides: dict[str, float] | None = None,
    kappa_backend: KappaBackend | None = None,
    spec: PlantSpec | str | None = None,
    progress: bool = False,
    sets: list[str] | tuple = (),
) -> ExperimentResult:
    """Run the paper experiment `name`; kappa runs use `kappa_backend` (default: the Python reference).

    overrides: {"h", "eps", "ts", "duration"} as on the command line; spec: another spec (a name,
    a path or a PlantSpec) to run the experiment for; sets: `key.path=value` overrides.
    """
    if name not in SCENARIOS:
        raise ExperimentError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    experiment = load_experiment(name, sets, spec=spec, shorthands=overrides)
    return run_experiment(experiment, kappa_backend, progress=progress)
