"""Evaluating a candidate: M samples cut into fixed batches, run here, on local processes or on Dask.

A task is plain data (the resolved experiment's echo, the candidate, the rows of the Monte Carlo
set it covers) and its result depends on nothing else, so it may run anywhere and any number of
times: the batches are fixed by the set and `batch_size`, never by the number of workers, and the
results are put back in sample order. That is why 1 worker, K local workers and a Dask cluster
give bit-identical scores for the same seed, and why a Dask worker that dies costs only time:
the scheduler runs its lost tasks again elsewhere and gets the same numbers.

Local workers are a `concurrent.futures.ProcessPoolExecutor` (spawned, so CasADi starts clean in
each); `--dask tcp://HOST:PORT` sends the same tasks through `dask.distributed.Client.map`. A
worker resolves the experiment once per process (cached by its echo) and keeps the compiled
controller per (spec, options); the spec must be loadable there under the same name or path.
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np

from kappa.sim.experiment import Experiment, resolve
from kappa.sim.tuning.batch import simulate_batch
from kappa.sim.tuning.objective import METRICS, sample_metrics
from kappa.sim.tuning.samples import MonteCarloSet

#: Samples per task: small enough to spread over workers, large enough that the mapped step pays.
DEFAULT_BATCH_SIZE = 64

_EXPERIMENTS: dict[str, Experiment] = {}


@dataclass(frozen=True)
class Task:
    """One batch of one candidate: everything a worker needs, as plain data."""

    echo: str  # the resolved experiment (JSON)
    controller: int
    tunables: dict
    innovation_limit: float | None
    window: tuple
    rows: dict  # MonteCarloSet.to_json() of the batch


def run_task(task: Task) -> dict[str, np.ndarray]:
    """The per-sample metrics of one batch (the function workers run)."""
    experiment = _EXPERIMENTS.get(task.echo)
    if experiment is None:
        from pathlib import Path

        experiment = resolve(json.loads(task.echo), Path("/"), "tune")
        if len(_EXPERIMENTS) > 8:
            _EXPERIMENTS.clear()
        _EXPERIMENTS[task.echo] = experiment
    samples = MonteCarloSet.from_json(task.rows)
    tunables = dict(task.tunables)
    trace = simulate_batch(experiment, samples, task.controller, tunables, task.innovation_limit)
    limit = experiment.spec.tunable_values({**experiment.config.controllers[task.controller].tunables,
                                            **tunables})["torque_limit"]
    return sample_metrics(trace, tuple(task.window), limit)


def tasks_for(experiment: Experiment, samples: MonteCarloSet, controller: int, tunables: dict,
              innovation_limit: float | None, window: tuple, batch_size: int = DEFAULT_BATCH_SIZE) -> list[Task]:
    echo = json.dumps(experiment.echo(), sort_keys=True)
    return [Task(echo, controller, dict(tunables), innovation_limit, tuple(window),
                 samples.rows(range(start, min(start + batch_size, samples.size))).to_json())
            for start in range(0, samples.size, batch_size)]


def combine(results: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([r[k] for r in results]) for k in METRICS}


class Evaluator:
    """Runs tasks in order here (one worker); subclasses spread them, results in task order."""

    description = "1 worker (this process)"

    def map(self, tasks: list[Task]) -> list[dict[str, np.ndarray]]:
        return [run_task(t) for t in tasks]

    def close(self) -> None:
        pass

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LocalEvaluator(Evaluator):
    """K worker processes on this machine. A worker that dies breaks the pool: a new pool runs the
    candidate's tasks again (at most `restarts` times per candidate), so it costs only time."""

    def __init__(self, workers: int, restarts: int = 2) -> None:
        if workers < 1:
            raise ValueError(f"--workers {workers}: allowed: 1 or more")
        self.workers, self.restarts = workers, restarts
        self.description = f"{workers} local worker processes"
        self.pools_started = 0
        self._pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        self.pools_started += 1
        return ProcessPoolExecutor(self.workers, mp_context=get_context("spawn"))

    def map(self, tasks: list[Task]) -> list[dict[str, np.ndarray]]:
        from concurrent.futures.process import BrokenProcessPool

        for attempt in range(self.restarts + 1):
            try:
                return list(self._pool.map(run_task, tasks))
            except BrokenProcessPool:
                self._pool.shutdown(wait=False, cancel_futures=True)
                if attempt == self.restarts:
                    raise
                self._pool = self._new_pool()
        raise AssertionError("unreachable")  # pragma: no cover

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskEvaluator(Evaluator):
    """A Dask distributed scheduler at `address` (tcp://HOST:PORT) and its workers."""

    def __init__(self, address: str, timeout_s: float = 10.0) -> None:
        from distributed import Client

        try:
            self._client = Client(address, timeout=timeout_s)
        except OSError as exc:
            raise ConnectionError(f"--dask {address}: no Dask scheduler answered ({exc})") from None
        except (ValueError, TypeError) as exc:
            raise ValueError(f"--dask {address}: {exc}; allowed: tcp://HOST:PORT") from None
        self.description = f"Dask scheduler {address}"

    def map(self, tasks: list[Task]) -> list[dict[str, np.ndarray]]:
        # pure=False: every task runs (no reuse of an earlier key); results gathered in task order
        futures = self._client.map(run_task, tasks, pure=False, retries=2)
        return self._client.gather(futures)

    def close(self) -> None:
        self._client.close()


def evaluator(workers: int = 1, dask: str | None = None) -> Evaluator:
    if dask:
        return DaskEvaluator(dask)
    return LocalEvaluator(workers) if workers > 1 else Evaluator()
