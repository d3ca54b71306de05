"""The validation figure of `kappa identify`: measured and simulated angle on the held-out
segments, and their difference (matplotlib's Agg canvas, never a window)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from kappa.sim.identification.fit import FitResult


def plot_validation(result: FitResult, path: Path, title: str = "") -> Path:
    v = result.validation
    unit = result.spec.units["position"]
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True)
    breaks = np.flatnonzero(np.diff(v.t) <= 0) + 1        # segments share no line
    for part_t, part_m, part_s in zip(np.split(v.t, breaks), np.split(v.measured, breaks), np.split(v.simulated, breaks)):
        top.plot(part_t, part_m, color="0.3", lw=1.2, label="measured")
        top.plot(part_t, part_s, color="tab:blue", lw=1.0, ls="--", label="identified model")
        bottom.plot(part_t, part_m - part_s, color="tab:red", lw=0.8)
    handles, labels = top.get_legend_handles_labels()
    top.legend(handles[:2], labels[:2], loc="best")
    top.set_ylabel(f"angle [{unit}]")
    top.set_title(title or f"validation on held-out segments: fit {v.fit_percent:.1f} % (NRMSE)")
    bottom.set_ylabel(f"measured - model [{unit}]")
    bottom.set_xlabel("board time [s]")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    fig.savefig(tmp, dpi=110, format="png")
    tmp.replace(path)
    return path
