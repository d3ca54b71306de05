"""Determinism across evaluators: 1 worker, 2 local worker processes, a Dask cluster of 2 workers
(scheduler and workers started here as separate processes on 127.0.0.1, ephemeral ports), and the
same cluster with one worker killed in the middle of a candidate's batches.

Bounded: every wait has a timeout, every process is ended (and killed if it does not stop) at the
end. Marked slow: starting a cluster and two spawned pools costs 20-40 s on a shared machine.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kappa.sim.experiment import load_experiment
from kappa.sim.tuning.evaluate import DaskEvaluator, Evaluator, LocalEvaluator
from kappa.sim.tuning.search import Tuner
from support import SPECS

pytestmark = pytest.mark.slow

DASK = Path(sys.executable).with_name("dask")
START_TIMEOUT_S = 90.0

EXPERIMENT = """
spec = "{spec}"
duration = 0.8
[windows]
startup = 0.2
[reference]
kind = "harmonic"
amplitude = 0.03
frequency_hz = 1.0
[plant]
disturbance = {{ kind = "sine", amplitude = 2.0, omega_rad_s = 6.0 }}
[sensors]
encoder = {{ kind = "quantised", resolution = 1e-5 }}
gyro = {{ kind = "none" }}
[[controllers]]
kind = "kappa"
[tune]
tunables = {{ prediction_time = [0.02, 0.3], observer_eps = [0.005, 0.1] }}
[tune.uncertainty]
physical = {{ m = {{ kind = "uniform", low = 0.8, high = 1.2 }}, k = {{ kind = "uniform", low = 0.8, high = 1.2 }} }}
disturbance_amplitude = {{ kind = "uniform", low = 0.0, high = 4.0 }}
"""

RUN = dict(trials=3, samples=8)
BATCH = 2  # four tasks per candidate: the kill lands while some are outstanding


def _experiment(tmp_path):
    path = tmp_path / "msd.toml"
    path.write_text(EXPERIMENT.format(spec=SPECS / "mass_spring_damper.py"))
    return load_experiment(path)


def _fingerprint(result) -> str:
    """Everything a run found, as exact text (floats by repr)."""
    return json.dumps({"tuned": result.tuned, "trials": [(t["values"], t["objective"], t["percentiles"])
                                                        for t in result.trials],
                       "fresh": {k: (v.objective, v.metrics["rms_error"].tolist()) for k, v in result.fresh.items()}},
                      sort_keys=True)


@pytest.fixture
def cluster(tmp_path):
    """(address, worker processes) of a scheduler and 2 single-threaded workers without nannies."""
    if not DASK.exists():
        pytest.skip(f"no dask command line at {DASK} (pip install distributed)")
    info = tmp_path / "scheduler.json"
    logs = []
    procs = []

    def start(*args):
        log = open(tmp_path / f"dask-{len(procs)}.log", "w")
        logs.append(log)
        procs.append(subprocess.Popen([str(DASK), *args], stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path,
                                      start_new_session=True))
        return procs[-1]

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(info))
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (info.exists() and info.stat().st_size) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert info.exists(), "the Dask scheduler did not start"
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = [start("worker", "--scheduler-file", str(info), "--host", "127.0.0.1", "--nthreads", "1",
                         "--no-nanny", "--no-dashboard", "--death-timeout", "60",
                         "--local-directory", str(tmp_path / f"w{i}")) for i in range(2)]
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        yield address, workers
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        for log in logs:
            log.close()


class KillingDask(DaskEvaluator):
    """Kills one worker (SIGKILL, no nanny to restart it) once the first task of the second
    candidate has finished, with that candidate's other tasks still queued or running."""

    def __init__(self, address, victim) -> None:
        super().__init__(address)
        self.victim, self.calls, self.killed_with_pending = victim, 0, None

    def map(self, tasks):
        from distributed import wait

        from kappa.sim.tuning.evaluate import run_task

        self.calls += 1
        futures = self._client.map(run_task, tasks, pure=False, retries=2)
        if self.calls == 2:
            wait(futures, return_when="FIRST_COMPLETED", timeout=120)
            self.killed_with_pending = sum(not f.done() for f in futures)
            os.killpg(self.victim.pid, signal.SIGKILL)
            self.victim.wait(timeout=20)
        return self._client.gather(futures)


def test_same_result_on_1_and_2_local_workers_and_dask(tmp_path, cluster):
    address, workers = cluster
    experiment = _experiment(tmp_path)
    one = _fingerprint(Tuner(experiment, evaluator=Evaluator(), batch_size=BATCH).run(**RUN))
    with LocalEvaluator(2) as pool:
        two = _fingerprint(Tuner(experiment, evaluator=pool, batch_size=BATCH).run(**RUN))
    with DaskEvaluator(address) as dask:
        on_dask = _fingerprint(Tuner(experiment, evaluator=dask, batch_size=BATCH).run(**RUN))
        workers_used = len(dask._client.scheduler_info()["workers"])
    assert workers_used == 2
    assert one == two == on_dask

    with KillingDask(address, workers[1]) as killing:
        after_kill = _fingerprint(Tuner(experiment, evaluator=killing, batch_size=BATCH).run(**RUN))
        left = len(killing._client.scheduler_info()["workers"])
    assert workers[1].poll() is not None and left == 1  # the worker is gone; its tasks ran elsewhere
    assert killing.killed_with_pending is not None and killing.killed_with_pending > 0
    assert after_kill == one


class KillingPool(LocalEvaluator):
    """Kills one of its worker processes once the first task of the second candidate is done."""

    def __init__(self) -> None:
        super().__init__(2)
        self.calls = 0

    def map(self, tasks):
        self.calls += 1
        if self.calls != 2:
            return super().map(tasks)
        from concurrent.futures import FIRST_COMPLETED, wait

        from kappa.sim.tuning.evaluate import run_task

        futures = [self._pool.submit(run_task, t) for t in tasks]
        wait(futures, timeout=120, return_when=FIRST_COMPLETED)
        victim = next(iter(self._pool._processes.values()))  # the pool's own worker process
        os.kill(victim.pid, signal.SIGKILL)
        victim.join(timeout=20)
        return super().map(tasks)  # the broken pool is replaced and the candidate run again


def test_a_local_worker_killed_mid_run_costs_only_time(tmp_path):
    experiment = _experiment(tmp_path)
    one = _fingerprint(Tuner(experiment, evaluator=Evaluator(), batch_size=BATCH).run(**RUN))
    with KillingPool() as pool:
        after_kill = _fingerprint(Tuner(experiment, evaluator=pool, batch_size=BATCH).run(**RUN))
        assert pool.pools_started == 2
    assert after_kill == one
