"""Plots, CSV and the markdown reproduction report for scenario results."""

from __future__ import annotations

import csv
from pathlib import Path

from kappa.sim import plots
from kappa.sim.scenarios import SCENARIOS, ScenarioResult

METRIC_COLUMNS = (
    ("rms_error_rad", "RMS error [rad]"),
    ("max_error_rad", "max error [rad]"),
    ("peak_torque_nm", "peak torque [N m]"),
    ("rms_torque_nm", "RMS torque [N m]"),
    ("saturated_fraction", "saturated"),
    ("wall_time_s", "controller time [s]"),
)


def write_plot(result: ScenarioResult, out_dir: Path, torque_limit: float) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{result.name}.png"
    traces = [r.trace for r in result.runs]
    if SCENARIOS[result.name].plot == "estimation":
        plots.plot_estimation(traces, path, eta_signal="eta_effective")
    else:
        plots.plot_runs(traces, path, torque_limit, f"{result.name}: {result.title}")
    return path


def write_csv(result: ScenarioResult, path: Path) -> Path:
    """Long format, one row per run and sample: opens in PlotJuggler, pandas and spreadsheets."""
    path.parent.mkdir(parents=True, exist_ok=True)
    extras = sorted({k for r in result.runs for k in r.trace.extras})
    columns = ["t", "x1", "x2", "y", "r", "rd", "rdd", "u", "kappa", "d", "eta"]
    tmp = path.with_suffix(path.suffix + ".part")
    with tmp.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["run", *columns, *extras])
        for run in result.runs:
            tr = run.trace
            arrays = [getattr(tr, c) for c in columns] + [tr.extras.get(k) for k in extras]
            for i in range(len(tr.t)):
                writer.writerow([run.label] + [repr(float(a[i])) if a is not None else "" for a in arrays])
    tmp.replace(path)  # a reader never sees half a file
    return path


def metrics_table(result: ScenarioResult) -> list[str]:
    head = "| run | controller | " + " | ".join(h for _, h in METRIC_COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(METRIC_COLUMNS) + 2)]
    for run in result.runs:
        cells = [f"{run.metrics[k]:.4g}" for k, _ in METRIC_COLUMNS]
        lines.append(f"| {run.label} | {run.controller_kind} | " + " | ".join(cells) + " |")
    return lines


def write_report(results: list[ScenarioResult], out_dir: Path, torque_limit: float,
                 header: list[str] | None = None) -> Path:
    """report.md with, per scenario, the plot, the metrics and each claim of the paper checked."""
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = header or ["# kappa: reproduction of Pak et al. (2024) in simulation", ""]
    total = sum(len(r.claims) for r in results)
    held = sum(c.holds for r in results for c in r.claims)
    lines += [f"{held} of {total} claims hold as measured.", ""]
    for result in results:
        plot = write_plot(result, out_dir, torque_limit)
        settings = ", ".join(f"{k} = {v:g}" for k, v in result.settings.items())
        lines += [f"## {result.name}: {result.title}", "", f"Settings: {settings}.", "",
                  f"![{result.name}]({plot.name})", ""]
        lines += metrics_table(result) + [""]
        for claim in result.claims:
            mark = "holds" if claim.holds else "does NOT hold"
            lines.append(f"- **{mark}**: {claim.text}. Measured: {claim.measured}.")
        lines.append("")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
