"""Plot a telemetry capture with the paper's panels: angle and reference, error, torque, kappa."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from kappa.host.telemetry_capture import FaultLog, OverrunCount
from kappa.host.telemetry_log import CaptureFileError, read_capture
from kappa.sim.plots import plot_runs

#: Telemetry fields the panels need (names from the manifest's telemetry layout).
REQUIRED = ("y", "r", "u", "kappa")

def capture_events(path: Path) -> list[tuple[float, str]]:
    """The faults the board raised during the capture (its summary's `faults`) and the first
    frame whose overrun counter moved (labelled with how many periods the capture missed in
    all), as (time [s] on the plot's axis: from the first frame, label), in time order."""
    cap = read_capture(path)
    if "t_ms" not in cap.columns or len(cap) == 0:
        return []
    t_ms = cap.columns["t_ms"]
    events = [((t - t_ms[0]) * 1e-3, name) for name, t in FaultLog.items(cap.summary.get("faults", "none"))]
    if OverrunCount.FIELD in cap.columns:
        counter = cap.columns[OverrunCount.FIELD]
        moved = np.flatnonzero(np.diff(counter) != 0)
        if moved.size:
            missed = OverrunCount.missed(counter[0], counter[-1])
            events.append(((t_ms[moved[0] + 1] - t_ms[0]) * 1e-3, f"overruns ({missed})"))
    return sorted(events)


def capture_as_trace(path: Path, label: str = "board") -> SimpleNamespace:
    """The capture as the duck-typed trace `sim.plots.plot_runs` draws (measured angle as x1)."""
    cap = read_capture(path)
    missing = [f for f in REQUIRED if f not in cap.columns]
    if missing:
        raise CaptureFileError(f"{path}: telemetry lacks the fields {missing} the plot needs")
    if len(cap) == 0:
        raise CaptureFileError(f"{path}: the capture holds no frames")
    c = cap.columns
    t = c["t_ms"] * 1e-3 if "t_ms" in c else c["t_host_s"] - c["t_host_s"][0]
    return SimpleNamespace(t=t - t[0], x1=c["y"], r=c["r"], error=c["y"] - c["r"], u=c["u"],
                           kappa=c["kappa"], reports_kappa=True, label=label)

def plot_capture(path: Path, out: Path, torque_limit: float, title: str | None = None) -> Path:
    trace = capture_as_trace(path)
    return plot_runs([trace], out, torque_limit, title or f"telemetry: {Path(path).name}",
                     events=capture_events(path))
