"""Robust tuning of a spec's tunables over Monte Carlo uncertainty (`kappa tune`).

samples: the Monte Carlo set (common random numbers); batch: many samples of one run at once;
objective: per-sample metrics, percentiles, the ESO's eigenvalues; evaluate: batches on 1 / K
local / Dask workers; search: Optuna over the candidates; report: JSON, tuned experiment, plots.
"""

from pathlib import Path

#: Shipped experiments with a [tune] table (`kappa tune NAME`).
EXAMPLES_DIR = Path(__file__).resolve().parent / "examples"
