"""Plots, CSV and the markdown reproduction report for experiment results, in the spec's units.

Every file is written through a temporary name and a rename (`sim.output_files`).
"""

from __future__ import annotations

import csv
from pathlib import Path

from kappa.sim import plots
from kappa.sim.experiment_run import AFTER_STARTUP, WHOLE, ExperimentResult
from kappa.sim.metrics import metric_key
from kappa.sim.output_files import replace_atomically

#: (unit-free metric, header, unit role or None) of the report's table.
METRIC_COLUMNS = (
    ("rms_error", "RMS error", "position"),
    ("max_error", "max error", "position"),
    ("peak_torque", "peak torque", "torque"),
    ("rms_torque", "RMS torque", "torque"),
    ("saturated_fraction", "saturated", None),
    ("wall_time_s", "controller time [s]", None),
)


def _header(title: str, role: str | None, units: dict[str, str]) -> str:
    return f"{title} [{units[role]}]" if role else title


def write_plot(result: ExperimentResult, out_dir: Path, torque_limit: float | None = None) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{result.name}.png"
    traces = [r.trace for r in result.runs]
    limit = result.torque_limit if torque_limit is None else torque_limit
    plot = result.experiment.config.plot if result.experiment else "runs"
    if plot == "estimation":
        plots.plot_estimation(traces, path, eta_signal="eta_effective", units=result.units)
    else:
        plots.plot_runs(traces, path, limit, f"{result.name}: {result.title}", units=result.units)
    return path


def write_csv(result: ExperimentResult, path: Path) -> Path:
    """Long format, one row per run and sample: opens in PlotJuggler, pandas and spreadsheets."""
    path.parent.mkdir(parents=True, exist_ok=True)
    extras = sorted({k for r in result.runs for k in r.trace.extras})
    columns = ["t", "x1", "x2", "y", "r", "rd", "rdd", "u", "kappa", "d", "eta"]

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["run", *columns, *extras])
            for run in result.runs:
                tr = run.trace
                arrays = [getattr(tr, c) for c in columns] + [tr.extras.get(k) for k in extras]
                for i in range(len(tr.t)):
                    writer.writerow([run.label] + [repr(float(a[i])) if a is not None else "" for a in arrays])

    return replace_atomically(path, write)  # a reader never sees half a file


def metrics_table(result: ExperimentResult) -> list[str]:
    """Markdown table of the whole-run metrics, the sensors each controller reads, and for every
    window the experiment declares its RMS error beside the whole run's."""
    units = result.units
    windows = [w for w in (result.runs[0].windows if result.runs else {}) if w != WHOLE]
    heads = [_header(h, role, units) for _, h, role in METRIC_COLUMNS]
    heads += [_header(f"RMS error, {result.window_label(w)}", "position", units) for w in windows]
    lines = ["| run | controller | sensors | " + " | ".join(heads) + " |", "|" + "---|" * (len(heads) + 3)]
    for run in result.runs:
        cells = [f"{run.metrics[metric_key(k, units)]:.4g}" for k, _, _ in METRIC_COLUMNS]
        cells += [f"{run.metric('rms_error', w):.4g}" for w in windows]
        lines.append(f"| {run.label} | {run.controller_kind} | {run.sensors_used} | " + " | ".join(cells) + " |")
    return lines


def claim_lines(result: ExperimentResult) -> list[str]:
    lines = []
    for claim in result.claims:
        mark = "holds" if claim.holds else "does NOT hold"
        note = f"; {claim.note}" if claim.note else ""
        lines.append(f"- **{mark}** (scored on: {claim.window}{note}): {claim.text}. Measured: {claim.measured}.")
    return lines


def window_comparison(result: ExperimentResult) -> list[str]:
    """For fig13-like results: each condition's RMS errors on both windows, side by side."""
    from kappa.sim.claims import fig13_pairs

    if not result.runs or AFTER_STARTUP not in result.runs[0].windows:
        return []
    try:
        pairs = fig13_pairs(result)
    except Exception:  # not a comparison of the ESO law with backstepping
        return []
    unit = result.units["position"]
    after = result.window_label(AFTER_STARTUP)
    lines = [f"| condition | ESO law, whole run [{unit}] | backstepping, whole run [{unit}] | better |"
             f" ESO law, {after} [{unit}] | backstepping, {after} [{unit}] | better |", "|---|---|---|---|---|---|---|"]
    for condition, eso, bs in pairs:
        cells = []
        for window in (WHOLE, AFTER_STARTUP):
            a, b = eso.metric("rms_error", window), bs.metric("rms_error", window)
            cells += [f"{a:.5f}", f"{b:.5f}", "ESO law" if a < b else "backstepping"]
        lines.append(f"| {condition} | " + " | ".join(cells) + " |")
    return lines


def write_report(results: list[ExperimentResult], out_dir: Path, torque_limit: float | None = None,
                 header: list[str] | None = None) -> Path:
    """report.md with, per experiment, the plot, the metrics and each claim of the paper checked."""
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = header or ["# kappa: reproduction of Pak et al. (2024) in simulation", ""]
    total = sum(len(r.claims) for r in results)
    held = sum(c.holds for r in results for c in r.claims)
    lines += [f"{held} of {total} claims hold as measured. Each claim names the window it is scored on.", ""]
    for result in results:
        plot = write_plot(result, out_dir, torque_limit)
        settings = ", ".join(f"{k} = {v:g}" for k, v in result.settings.items())
        spec = result.experiment.spec.name if result.experiment else ""
        lines += [f"## {result.name}: {result.title}", "", f"Spec {spec}; settings: {settings}.", "",
                  f"![{result.name}]({plot.name})", ""]
        lines += metrics_table(result) + [""]
        comparison = window_comparison(result)
        if comparison:
            lines += ["RMS tracking error by window:", ""] + comparison + [""]
        lines += claim_lines(result)
        lines.append("")
    path = out_dir / "report.md"
    return replace_atomically(path, lambda tmp: tmp.write_text("\n".join(lines)))
