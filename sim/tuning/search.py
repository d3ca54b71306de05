"""The search: Optuna over the chosen tunables, scored on a fixed Monte Carlo set, checked on a fresh one.

Why Optuna's TPE sampler: the score is a noisy-looking, non-smooth function of a few bounded
parameters (a percentile of saturating closed loops), evaluated at a cost of M full runs, so a
model-based sampler that needs no gradients and handles constraints is what pays; TPE does both
(`Trial.set_constraint`), takes log-scaled ranges for time constants, and with a fixed seed and
trials run one after the other its suggestions depend only on the scores seen, which are
themselves fixed by the seed (common random numbers). Optuna is well kept and already ships the
samplers; CMA-ES would need the extra `cmaes` package and does worse on 2-3 parameters with a
few dozen trials. "random" is there as the plain baseline.

The spec's defaults (the controller's tunables) are the first trial whenever they lie inside
the bounds, so the tuned values are never worse than the defaults on the tuning set. The result
is then scored again, with the defaults, on a fresh set drawn with another seed: that is the
number to believe (the tuning set's scores are optimistic by construction).

Ranges: tunables whose lower bound is > 0 are searched on a log scale (time constants and
limits act multiplicatively), others (control_weight from 0) linearly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kappa.sim import experiment_schema as schema
from kappa.sim.experiment import Experiment
from kappa.sim.experiment_run import windows_of
from kappa.sim.tuning.batch import controller_for
from kappa.sim.tuning.evaluate import Evaluator, combine, tasks_for
from kappa.sim.tuning.objective import observer_spectral_radius, percentile
from kappa.sim.tuning.samples import MonteCarloSet, draw

#: The constraints of the [tune] table that bound a percentile of a per-sample metric.
METRIC_CONSTRAINTS = ("saturated_fraction", "rms_torque", "torque_variation")


@dataclass
class Evaluation:
    """One candidate on one Monte Carlo set: per-sample metrics, their percentiles, the observer."""

    values: dict[str, float]
    metrics: dict[str, np.ndarray]
    percentiles: dict[str, float]
    observer_radius: float
    violations: dict[str, float]  # <= 0 where met

    @property
    def objective(self) -> float:
        return self.percentiles["rms_error"]

    @property
    def feasible(self) -> bool:
        return all(v <= 0.0 for v in self.violations.values()) and math.isfinite(self.objective)


@dataclass
class TuneResult:
    experiment: Experiment
    tune: schema.Tune
    default: dict[str, float]
    tuned: dict[str, float] | None
    trials: list[dict] = field(default_factory=list)
    tuning: dict[str, Evaluation] = field(default_factory=dict)  # "default", "tuned" on the tuning set
    fresh: dict[str, Evaluation] = field(default_factory=dict)  # the same on the fresh set
    fresh_seed: int = 0
    fresh_samples: int = 0
    evaluator: str = ""

    def pareto(self) -> list[int]:
        """Trial numbers on the feasible front of (P95 RMS error, P95 torque variation)."""
        points = [(t["objective"], t["percentiles"]["torque_variation"], t["number"]) for t in self.trials
                  if t["feasible"]]
        front = []
        for e, v, n in points:
            if not any((e2 <= e and v2 <= v) and (e2 < e or v2 < v) for e2, v2, _ in points):
                front.append(n)
        return sorted(front)


class Tuner:
    """Tunes controller `tune.controller` of `experiment` within `tune` (a resolved [tune] table)."""

    def __init__(self, experiment: Experiment, tune: schema.Tune | None = None, evaluator: Evaluator | None = None,
                 batch_size: int | None = None) -> None:
        self.experiment = experiment
        self.tune = tune or experiment.config.tune
        if self.tune is None:
            raise ValueError("the experiment has no [tune] table; allowed: an experiment file with [tune] (see"
                             " README, kappa tune)")
        self.evaluator = evaluator or Evaluator()
        self.batch_size = batch_size
        self.controller = self.tune.controller
        self.window = windows_of(experiment)[self.tune.objective.window]
        c = experiment.config.controllers[self.controller]
        limit = c.options.innovation_limit
        self.default = {name: (float(limit) if limit != "none" else math.nan) if name == "innovation_limit"
                        else float(c.tunables[name]) for name in self.tune.tunables}

    # ------------------------------------------------------------------ one candidate
    def evaluate(self, values: dict[str, float], samples: MonteCarloSet) -> Evaluation:
        tunables = {k: v for k, v in values.items() if k != "innovation_limit"}
        limit = values.get("innovation_limit")
        limit = None if limit is None or math.isnan(limit) else float(limit)
        from kappa.sim.tuning.evaluate import DEFAULT_BATCH_SIZE

        tasks = tasks_for(self.experiment, samples, self.controller, tunables, limit, self.window,
                          self.batch_size or DEFAULT_BATCH_SIZE)
        metrics = combine(self.evaluator.map(tasks))
        q = self.tune.objective.percentile
        percentiles = {k: percentile(v, q) for k, v in metrics.items()}
        law, c = controller_for(self.experiment, self.controller, limit)
        full = {**c.tunables, **tunables, "sample_time": self.experiment.config.sample_time}
        radius = observer_spectral_radius(law, self.experiment.spec.tunable_values(full))
        cons = self.tune.constraints
        violations = {}
        for name in METRIC_CONSTRAINTS:
            bound = getattr(cons, name)
            if bound is not None:
                violations[name] = percentiles[name] - bound
        if cons.observer_stable:
            violations["observer_stable"] = radius - (1.0 - cons.observer_margin)
        return Evaluation(dict(values), metrics, percentiles, radius, violations)

    # ------------------------------------------------------------------ the search
    def run(self, trials: int | None = None, samples: int | None = None, seed: int | None = None,
            fresh_seed: int | None = None, fresh_samples: int | None = None) -> TuneResult:
        import optuna

        tune = self.tune
        trials = trials if trials is not None else tune.trials
        samples = samples if samples is not None else tune.samples
        seed = seed if seed is not None else tune.seed
        fresh_seed = fresh_seed if fresh_seed is not None else seed + 1
        fresh_samples = fresh_samples if fresh_samples is not None else samples
        if fresh_seed == seed:
            raise ValueError(f"--fresh-seed {fresh_seed}: the fresh set needs another seed than --seed {seed}")
        tuning_set = draw(tune.uncertainty, samples, seed)
        evaluations: list[Evaluation] = []

        def objective(trial) -> float:
            values = {}
            for name, (low, high) in tune.tunables.items():
                values[name] = low if low == high else trial.suggest_float(name, low, high, log=low > 0.0)
            ev = self.evaluate(values, tuning_set)
            evaluations.append(ev)
            for key in sorted(ev.violations):  # feasible where every value <= 0 (TPE uses them)
                trial.set_constraint(key, ev.violations[key])
            return ev.objective if math.isfinite(ev.objective) else 1e300

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        if tune.sampler == "random":
            sampler = optuna.samplers.RandomSampler(seed=seed)
        else:
            sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, max(1, trials // 3)))
        study = optuna.create_study(direction="minimize", sampler=sampler)
        inside = all(low <= self.default[n] <= high for n, (low, high) in tune.tunables.items()
                     if not math.isnan(self.default[n]))
        if inside and not any(math.isnan(v) for v in self.default.values()):
            study.enqueue_trial({n: v for n, v in self.default.items() if tune.tunables[n][0] != tune.tunables[n][1]})
        study.optimize(objective, n_trials=trials)

        records = []
        for number, ev in enumerate(evaluations):
            records.append({"number": number, "values": ev.values, "objective": ev.objective,
                            "percentiles": ev.percentiles, "observer_radius": ev.observer_radius,
                            "violations": ev.violations, "feasible": ev.feasible})
        feasible = [ev for ev in evaluations if ev.feasible]
        best = min(feasible, key=lambda ev: ev.objective) if feasible else None
        result = TuneResult(self.experiment, tune, dict(self.default), dict(best.values) if best else None,
                            records, fresh_seed=fresh_seed, fresh_samples=fresh_samples,
                            evaluator=self.evaluator.description)
        default_values = {n: v for n, v in self.default.items()}
        result.tuning["default"] = self.evaluate(default_values, tuning_set)
        fresh_set = draw(tune.uncertainty, fresh_samples, fresh_seed)
        result.fresh["default"] = self.evaluate(default_values, fresh_set)
        if best is not None:
            result.tuning["tuned"] = best
            result.fresh["tuned"] = self.evaluate(best.values, fresh_set)
        return result
