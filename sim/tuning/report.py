"""The evidence of a tune: its JSON object, the tuned experiment, and two PNG figures.

- `to_json`: one object with everything to reproduce the run (the resolved experiment with its
  [tune] table, seeds, sizes, the command line's numbers) and everything it found: `tuned.NAME`,
  `objective.default` / `objective.tuned` on the fresh set (and on the tuning set),
  `constraints.NAME.value` (the tuned values' on the fresh set) with the limit and the defaults',
  every trial, the Pareto front and the fresh set's per-sample RMS errors of both.
- `tuned_experiment`: the experiment with the tuned values in the controller, as a JSON echo
  that `kappa sim`, `kappa sil` and `kappa pil` run.
- `plot_pareto`: P95 RMS tracking error against P95 torque variation per second (chatter) for
  every trial, feasible or not, with the front, the defaults and the tuned values marked.
- `plot_distributions`: the empirical distribution of the per-sample RMS error on the fresh set,
  defaults against tuned, with the percentile the objective uses.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from kappa.sim.metrics import metric_key
from kappa.sim.output_files import replace_atomically
from kappa.sim.tuning.search import METRIC_CONSTRAINTS, Evaluation, TuneResult


def _num(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _constraint_rows(result: TuneResult) -> dict:
    cons = result.tune.constraints
    rows = {}
    for name in METRIC_CONSTRAINTS:
        limit = getattr(cons, name)
        if limit is not None:
            rows[name] = {"limit": limit, "statistic": f"p{result.tune.objective.percentile:g}",
                          "value": _num(result.fresh["tuned"].percentiles[name]) if "tuned" in result.fresh else None,
                          "default": _num(result.fresh["default"].percentiles[name]),
                          "met": bool("tuned" in result.fresh and result.fresh["tuned"].violations[name] <= 0.0)}
    if cons.observer_stable:
        rows["observer_stable"] = {
            "limit": 1.0 - cons.observer_margin, "statistic": "spectral radius of the discrete ESO error dynamics",
            "value": _num(result.fresh["tuned"].observer_radius) if "tuned" in result.fresh else None,
            "default": _num(result.fresh["default"].observer_radius),
            "met": bool("tuned" in result.fresh and result.fresh["tuned"].violations["observer_stable"] <= 0.0)}
    return rows


def _evaluation(ev: Evaluation) -> dict:
    return {"values": ev.values, "percentiles": {k: _num(v) for k, v in ev.percentiles.items()},
            "observer_radius": _num(ev.observer_radius), "feasible": ev.feasible}


def to_json(result: TuneResult, settings: dict) -> dict:
    tune, experiment = result.tune, result.experiment
    units = experiment.units
    q = tune.objective.percentile
    fresh, tuning = result.fresh, result.tuning
    return {
        "experiment_name": experiment.name,
        "title": experiment.title,
        "spec": {"name": experiment.spec.name, "hash": experiment.spec.hash},
        "units": units,
        "tuned": result.tuned,
        "default": result.default,
        "bounds": tune.tunables,
        "objective": {
            "name": f"p{q:g}_{metric_key('rms_error', units)}", "percentile": q, "window": tune.objective.window,
            "default": _num(fresh["default"].objective),
            "tuned": _num(fresh["tuned"].objective) if "tuned" in fresh else None,
            "improvement": (_num(1.0 - fresh["tuned"].objective / fresh["default"].objective)
                            if "tuned" in fresh and fresh["default"].objective > 0 else None),
            "set": "fresh",
            "tuning_set": {"default": _num(tuning["default"].objective),
                           "tuned": _num(tuning["tuned"].objective) if "tuned" in tuning else None},
        },
        "constraints": _constraint_rows(result),
        "feasible": result.tuned is not None,
        "samples": settings["samples"],
        "trials": settings["trials"],
        "seed": settings["seed"],
        "fresh_samples": result.fresh_samples,
        "fresh_seed": result.fresh_seed,
        "sampler": tune.sampler,
        "evaluator": result.evaluator,
        "units_of_metrics": {"rms_error": units["position"], "rms_torque": units["torque"],
                             "torque_variation": f"{units['torque']}/s", "saturated_fraction": ""},
        "fresh": {k: _evaluation(v) for k, v in fresh.items()},
        "fresh_rms_error": {k: [_num(x) for x in v.metrics["rms_error"]] for k, v in fresh.items()},
        "history": [{**t, "objective": _num(t["objective"]), "observer_radius": _num(t["observer_radius"]),
                     "percentiles": {k: _num(v) for k, v in t["percentiles"].items()},
                     "violations": {k: _num(v) for k, v in t["violations"].items()}} for t in result.trials],
        "pareto": result.pareto(),
        "experiment": experiment.echo(),
    }


def tuned_experiment(result: TuneResult) -> dict:
    """The experiment echo with only the tuned controller, carrying the tuned values."""
    echo = result.experiment.echo()
    c = echo["controllers"][result.tune.controller]
    values = dict(result.tuned or result.default)
    limit = values.pop("innovation_limit", None)
    c["tunables"] = {**c["tunables"], **values}
    if limit is not None and not math.isnan(limit):
        c.setdefault("options", {})["innovation_limit"] = limit
    c["label"] = f"{c.get('label') or 'kappa'} tuned"
    echo["controllers"] = [c]
    echo.pop("tune", None)
    return echo


def plot_pareto(result: TuneResult, path: Path) -> Path:
    units = result.experiment.units
    q = result.tune.objective.percentile
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.grid(True, alpha=0.3)
    finite = [t for t in result.trials if math.isfinite(t["objective"]) and
              math.isfinite(t["percentiles"]["torque_variation"])]
    for feasible, style in ((False, dict(marker="x", color="0.6", label="trial, constraint not met")),
                            (True, dict(marker="o", color="tab:blue", label="trial, feasible"))):
        pts = [t for t in finite if t["feasible"] == feasible]
        if pts:
            ax.scatter([t["percentiles"]["torque_variation"] for t in pts], [t["objective"] for t in pts], **style)
    front = sorted((t for t in finite if t["number"] in set(result.pareto())),
                   key=lambda t: t["percentiles"]["torque_variation"])
    if front:
        ax.step([t["percentiles"]["torque_variation"] for t in front], [t["objective"] for t in front],
                where="post", color="tab:blue", alpha=0.6, label="Pareto front (feasible)")
    for key, marker, color in (("default", "s", "tab:orange"), ("tuned", "*", "tab:green")):
        ev = result.tuning.get(key)
        if ev is not None and math.isfinite(ev.objective):
            ax.scatter([ev.percentiles["torque_variation"]], [ev.objective], marker=marker, s=140, color=color,
                       zorder=5, label=f"{key} {_values_text(ev.values)}")
    ax.set_xlabel(f"P{q:g} torque variation [{units['torque']}/s] (chatter)")
    ax.set_ylabel(f"P{q:g} RMS tracking error [{units['position']}]")
    ax.set_yscale("log")
    ax.set_title(f"{result.experiment.name}: tuning set, {len(result.trials)} trials")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_distributions(result: TuneResult, path: Path) -> Path:
    units = result.experiment.units
    q = result.tune.objective.percentile
    fig = Figure(figsize=(7.0, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.grid(True, alpha=0.3)
    for key, color in (("default", "tab:orange"), ("tuned", "tab:green")):
        ev = result.fresh.get(key)
        if ev is None:
            continue
        v = np.sort(ev.metrics["rms_error"])
        v = v[np.isfinite(v)]
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(ev.metrics["rms_error"]), where="post", color=color,
                    label=f"{key} {_values_text(ev.values)}")
        if math.isfinite(ev.objective):
            ax.axvline(ev.objective, color=color, linestyle="--", alpha=0.8, label=f"{key} P{q:g} = {ev.objective:.3g}")
    ax.axhline(q / 100.0, color="0.5", linewidth=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(f"RMS tracking error per sample [{units['position']}] ({result.tune.objective.window})")
    ax.set_ylabel("fraction of samples")
    ax.set_title(f"fresh Monte Carlo set: {result.fresh_samples} samples, seed {result.fresh_seed}")
    ax.legend(fontsize=8)
    return _save(fig, path)


def _values_text(values: dict) -> str:
    return "(" + ", ".join(f"{k} {v:.3g}" for k, v in values.items()) + ")"


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    return path


__all__ = ["to_json", "tuned_experiment", "plot_pareto", "plot_distributions"]
