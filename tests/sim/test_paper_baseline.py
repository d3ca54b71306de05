"""Each shipped paper experiment (sim/experiments/paper/*.toml) gives the metrics the hard-coded
scenarios gave before they became files.

tests/sim/data/paper_baseline.json holds `kappa sim FIG --json` and `kappa sil FIG --json` of
every scenario as the code computed them before issue #24 (commit bd2310e, wall times removed):
an independent computation of the same runs by the previous implementation. The experiment
files must reproduce every metric to 1e-9 relative (measured: exactly, 0 difference).
"""

import json
import math
from pathlib import Path

import pytest

from kappa.sim.experiment import load_experiment, paper_names
from kappa.sim.experiment_run import run_experiment

pytestmark = pytest.mark.slow

BASELINE = json.loads((Path(__file__).parent / "data" / "paper_baseline.json").read_text())
TOLERANCE = 1e-9  # relative, on every metric of every run


def compare(expected: dict, measured: dict) -> float:
    """Largest relative difference over every metric of every run; fails on any other difference."""
    assert measured["settings"] == expected["settings"]
    assert [r["label"] for r in measured["runs"]] == [r["label"] for r in expected["runs"]]
    worst = 0.0
    for old, new in zip(expected["runs"], measured["runs"]):
        for key, value in old.items():
            if isinstance(value, float):
                assert isinstance(new[key], float), (old["label"], key)
                worst = max(worst, abs(new[key] - value) / max(abs(value), 1e-300) if value else abs(new[key]))
            elif key != "label":
                assert new[key] == value, (old["label"], key, new[key], value)
    return worst


def test_the_baseline_covers_every_paper_experiment():
    assert sorted(BASELINE["sim"]) == sorted(paper_names()) == sorted(BASELINE["sil"])


@pytest.mark.parametrize("name", paper_names())
def test_paper_experiment_gives_the_scenario_metrics_in_simulation(name):
    worst = compare(BASELINE["sim"][name], run_experiment(load_experiment(name)).to_json())
    print(f"{name}: largest relative difference {worst:.3g}")
    assert worst <= TOLERANCE


@pytest.mark.parametrize("name", paper_names())
def test_paper_experiment_gives_the_scenario_metrics_in_sil(name):
    from kappa.host.commands.sil import sil_backend

    result = run_experiment(load_experiment(name), sil_backend, auto_implementation="float_c")
    worst = compare(BASELINE["sil"][name], result.to_json())
    print(f"{name} (SIL): largest relative difference {worst:.3g}")
    assert worst <= TOLERANCE and math.isfinite(worst)
