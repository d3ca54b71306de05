"""`kappa bench`'s tune section: batch sample-steps per second against the scalar simulation.

Measured side by side in one process (one core), on the same experiment (the shipped
lever_arm_robust example, its duration cut to `duration_s`): the scalar rate is `run_experiment`
of one sample (what `kappa sim` does, controller and plant in Python's loop), the batch rate
`simulate_batch` of `samples` samples at once. Process CPU time, not wall-clock, so that other
work on a shared machine does not count. The issue's targets (batch >= 50 x scalar and >= 5e6
sample-steps/s) are reported with whether they are met; they are not asserted anywhere.
"""

from __future__ import annotations

import time


def tune_benchmark(samples: int = 1024, duration_s: float = 2.0, repeats: int = 3) -> dict:
    from kappa.sim.experiment import load_experiment
    from kappa.sim.experiment_run import run_experiment
    from kappa.sim.tuning import EXAMPLES_DIR
    from kappa.sim.tuning.batch import simulate_batch
    from kappa.sim.tuning.samples import draw, sample_experiment

    experiment = load_experiment(EXAMPLES_DIR / "lever_arm_robust.toml", [f"duration={duration_s!r}"])
    steps = int(round(experiment.config.duration / experiment.config.sample_time)) + 1
    mc = draw(experiment.config.tune.uncertainty, samples, seed=0)
    single = sample_experiment(experiment, mc, 0, 0)
    run_experiment(single)  # warm-up: builds the Functions
    simulate_batch(experiment, mc, 0)
    scalar, batch = [], []
    for _ in range(repeats):
        t0 = time.process_time()
        run_experiment(single)
        scalar.append(time.process_time() - t0)
        t0 = time.process_time()
        simulate_batch(experiment, mc, 0)
        batch.append(time.process_time() - t0)
    scalar_rate = steps / min(scalar)
    batch_rate = samples * steps / min(batch)
    from kappa.sim.tuning import compiled

    return {"experiment": "lever_arm_robust", "compiled": compiled.compiler() is not None,
            "compiled_why_not": compiled.why_not, "steps": steps, "samples": samples,
            "scalar_steps_per_s": round(scalar_rate), "batch_sample_steps_per_s": round(batch_rate),
            "batch_to_scalar": round(batch_rate / scalar_rate, 2),
            "targets": {"batch_to_scalar_50": batch_rate >= 50 * scalar_rate,
                        "batch_5e6_sample_steps_per_s": batch_rate >= 5e6},
            "clock": "process CPU time, best of %d" % repeats}
