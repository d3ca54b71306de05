"""kappa tune's engine: the batch against the scalar simulation, the objective against numpy, common
random numbers, reproducibility, a small tune that helps on a fresh set, constraints, the observer.

Experiments are written by the tests (short durations, few samples and trials) so each test
stays within seconds; the long ones are marked slow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from kappa.codegen import observer
from kappa.sim.experiment import load_experiment
from kappa.sim.experiment_run import run_experiment, windows_of
from kappa.sim.tuning.batch import controller_for, simulate_batch
from kappa.sim.tuning.evaluate import Evaluator
from kappa.sim.tuning.objective import observer_matrix, observer_spectral_radius, percentile
from kappa.sim.tuning.samples import draw, sample_experiment
from kappa.sim.tuning.search import Tuner
from support import SPECS

LEVER = """
title = "lever arm, short"
spec = "lever_arm"
duration = {duration}
[windows]
startup = 0.2
[reference]
kind = "multisine"
frequencies_hz = [0.2, 0.5]
[plant]
disturbance = {{ kind = "sine", amplitude = 0.3, omega_rad_s = 0.5 }}
[sensors]
encoder = {{ kind = "quantised", counts_per_revolution = 1200 }}
gyro = {{ kind = "rate", rate_hz = 50.0, noise = 0.01 }}
[[controllers]]
kind = "kappa"
{options}
[tune]
samples = 4
trials = 3
tunables = {{ prediction_time = [0.05, 0.5], observer_eps = [0.005, 0.1] }}
[tune.uncertainty]
physical = {{ r1 = {{ kind = "uniform", low = 0.8, high = 1.2 }}, r2 = {{ kind = "normal", mean = 1.0, std = 0.1 }} }}
disturbance_amplitude = {{ kind = "uniform", low = -0.6, high = 0.6 }}
disturbance_omega = {{ kind = "uniform", low = 0.25, high = 2.0 }}
encoder_resolution = {{ kind = "uniform", low = 0.0, high = 0.01 }}
measurement_delay = {{ kind = "uniform", low = 0.0, high = 0.01 }}
actuation_delay = {{ kind = "uniform", low = 0.0, high = 0.01 }}
gyro_noise = {{ kind = "uniform", low = 0.0, high = 0.05 }}
"""

# The mass-spring-damper of tests/specs with its mass and stiffness 20 % uncertain, an unknown
# sinusoidal load and a 10 um encoder; the spec's defaults (h 0.1 s) track a 1 Hz sine poorly.
MSD = """
title = "mass-spring-damper, robust h and eps"
spec = "{spec}"
duration = 1.5
[windows]
startup = 0.3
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
samples = 12
trials = 8
seed = 3
tunables = {{ prediction_time = [0.02, 0.3], observer_eps = [0.005, 0.1] }}
[tune.uncertainty]
physical = {{ m = {{ kind = "uniform", low = 0.8, high = 1.2 }}, k = {{ kind = "uniform", low = 0.8, high = 1.2 }} }}
disturbance_amplitude = {{ kind = "uniform", low = 0.0, high = 4.0 }}
[tune.constraints]
saturated_fraction = 0.05
{constraints}
"""


def lever(tmp_path, duration=0.6, options=""):
    path = tmp_path / "lever.toml"
    path.write_text(LEVER.format(duration=duration, options=options))
    return load_experiment(path)


def msd(tmp_path, constraints=""):
    path = tmp_path / "msd.toml"
    path.write_text(MSD.format(spec=SPECS / "mass_spring_damper.py", constraints=constraints))
    return load_experiment(path)


# ----------------------------------------------------------------------------- batch = scalar
OPTIONS = [
    "",  # current, plain, observer velocity, innovation limit 0.05
    'options = { discretisation = "zoh" }',
    'options = { discretisation = "euler", innovation_limit = "none" }',
    'options = { velocity_source = "gyro" }',
    'options = { model_assisted = true }',
    'options = { discretisation = "zoh", model_assisted = true, velocity_source = "gyro", innovation_limit = 0.01 }',
]


@pytest.mark.parametrize("compile", [False, True], ids=["casadi-vm", "compiled"])
@pytest.mark.parametrize("options", OPTIONS)
def test_batch_equals_scalar_per_sample(tmp_path, options, compile):
    """Every sample of a batch against `run_experiment` of that sample (the scalar kappa sim path),
    with every uncertain quantity drawn (both delays, encoder, gyro noise, disturbance, plant).

    Tolerance 1e-12 relative to the signal's size: the batch's plant takes its physical values as an
    input instead of folded constants, which may change the last bit of a product; measured: 0
    (bit for bit) for every option here, on CasADi's virtual machine and compiled (sim.tuning.compiled;
    skipped without a C compiler). Numerics: the batch is the float64 Python reference only;
    the C back ends are checked against that reference elsewhere (tests/codegen, tests/fixed).
    """
    from kappa.sim.tuning import compiled

    if compile and compiled.compiler() is None:
        pytest.skip(f"no compiled batch: {compiled.why_not}")
    experiment = lever(tmp_path, options=options)
    samples = draw(experiment.config.tune.uncertainty, 4, seed=11)
    assert len(set(np.round(samples.values["measurement_delay"] / 0.002))) > 1  # the delays differ by sample
    batch = simulate_batch(experiment, samples, 0, compile=compile)
    for i in range(samples.size):
        trace = run_experiment(sample_experiment(experiment, samples, i, 0)).runs[0].trace
        for name in ("x1", "x2", "y", "u"):
            scalar, rows = getattr(trace, name), getattr(batch, name)[:, i]
            scale = max(1.0, float(np.max(np.abs(scalar))))
            assert np.max(np.abs(rows - scalar)) <= 1e-12 * scale, (name, i)


DISTURBANCES = [
    ("lever_arm", '{ kind = "csv", file = "d.csv" }', ""),
    ("lever_arm", '{ kind = "noise", std = 0.5, bandwidth_hz = 5.0 }', ""),
    ("msd", '{ kind = "step", amplitude = 2.0, time = 0.3 }', "disturbance_amplitude = { kind = 'uniform', low = -4.0, high = 4.0 }"),
    ("msd", '{ kind = "constant", value = 1.0 }', "disturbance_amplitude = { kind = 'normal', mean = 1.0, std = 0.5 }"),
]


@pytest.mark.parametrize("compile", [False, True], ids=["casadi-vm", "compiled"])
@pytest.mark.parametrize("plant, disturbance, extra", DISTURBANCES, ids=["csv", "noise", "msd-step", "msd-constant"])
def test_batch_equals_scalar_for_each_disturbance_and_a_plant_in_metres(tmp_path, plant, disturbance, extra, compile):
    """The other disturbance kinds (a CSV table: an MX interpolant; band-limited noise; step and
    constant with a drawn amplitude) and the mass-spring-damper (m, N, no gyro): batch = scalar to
    1e-12 relative (measured: bit for bit)."""
    from kappa.sim.tuning import compiled

    if compile and compiled.compiler() is None:
        pytest.skip(f"no compiled batch: {compiled.why_not}")
    t = np.linspace(0.0, 1.0, 11)
    (tmp_path / "d.csv").write_text("t,d\n" + "\n".join(f"{float(a)!r},{float(np.sin(3 * a))!r}" for a in t))
    spec = "lever_arm" if plant == "lever_arm" else str(SPECS / "mass_spring_damper.py")
    scale = {"lever_arm": ("r1", 0.5, "gyro = { kind = 'rate', noise = 0.02 }"), "msd": ("k", 0.03, "gyro = { kind = 'none' }")}
    name, target, gyro = scale[plant]
    (tmp_path / "e.toml").write_text(f"""
spec = "{spec}"
duration = 0.5
[reference]
kind = "point_to_point"
target = {target}
move_time = 0.3
[plant]
disturbance = {disturbance}
[sensors]
{gyro}
[[controllers]]
kind = "kappa"
[tune]
tunables = {{ prediction_time = [0.1, 0.3] }}
[tune.uncertainty]
physical = {{ {name} = {{ kind = "uniform", low = 0.8, high = 1.2 }} }}
{extra}
""")
    experiment = load_experiment(tmp_path / "e.toml")
    samples = draw(experiment.config.tune.uncertainty, 3, seed=2)
    batch = simulate_batch(experiment, samples, 0, compile=compile)
    for i in range(samples.size):
        trace = run_experiment(sample_experiment(experiment, samples, i, 0)).runs[0].trace
        for key in ("x1", "u"):
            scalar = getattr(trace, key)
            scale_i = max(1.0, float(np.max(np.abs(scalar))))
            assert np.max(np.abs(getattr(batch, key)[:, i] - scalar)) <= 1e-12 * scale_i, (key, i)


# ----------------------------------------------------------------------------- the objective
def test_objective_against_numpy_from_scalar_runs(tmp_path):
    """P95 of the per-sample RMS error in the window, computed by numpy from M scalar runs, and the
    constraint metrics against sim.metrics.window_metrics of those runs (1e-12 relative)."""
    experiment = lever(tmp_path)
    tuner = Tuner(experiment)
    samples = draw(experiment.config.tune.uncertainty, 6, seed=5)
    values = {"prediction_time": 0.15, "observer_eps": 0.03}
    ev = tuner.evaluate(values, samples)
    t0, t1 = windows_of(experiment)["after_startup"]
    rms, sat, rms_u, tv = [], [], [], []
    for i in range(samples.size):
        run = run_experiment(sample_experiment(experiment, samples, i, 0, tunables=values)).runs[0]
        tr = run.trace
        keep = (tr.t >= t0) & (tr.t <= t1)
        rms.append(np.sqrt(np.mean((tr.x1[keep] - tr.r[keep]) ** 2)))
        sat.append(run.windows["after_startup"]["saturated_fraction"])
        rms_u.append(run.windows["after_startup"]["rms_torque_nm"])
        tv.append(np.abs(np.diff(tr.u[keep])).sum() / (tr.t[keep][-1] - tr.t[keep][0]))
    assert ev.objective == pytest.approx(np.percentile(rms, 95), rel=1e-12)
    np.testing.assert_allclose(ev.metrics["rms_error"], rms, rtol=1e-12)
    np.testing.assert_allclose(ev.metrics["saturated_fraction"], sat, rtol=1e-12)
    np.testing.assert_allclose(ev.metrics["rms_torque"], rms_u, rtol=1e-12)
    np.testing.assert_allclose(ev.metrics["torque_variation"], tv, rtol=1e-12)
    assert ev.percentiles["torque_variation"] == pytest.approx(np.percentile(tv, 95), rel=1e-12)


def test_percentile_of_diverged_samples_is_inf():
    """A diverged sample (inf) above the percentile's rank makes the score inf, not nan; below it, it
    does not count (numpy's linear percentile of the finite part)."""
    v = np.array([1.0, 2.0, 3.0, np.inf])
    assert percentile(v, 95) == math.inf
    assert percentile(v, 50) == pytest.approx(np.percentile([1.0, 2.0, 3.0, 4.0], 50))
    assert percentile(np.array([1.0, 2.0, np.nan]), 10) == pytest.approx(np.percentile([1.0, 2.0, 3.0], 10))


# ----------------------------------------------------------------------------- common random numbers
class Recording(Evaluator):
    """Runs tasks here and keeps the sample rows every candidate was run on."""

    def __init__(self) -> None:
        self.rows: list[list[dict]] = []

    def map(self, tasks):
        self.rows.append([t.rows for t in tasks])
        return super().map(tasks)


def test_common_random_numbers(tmp_path):
    """Every candidate of the search runs on the very same samples; a row depends only on (seed,
    index), not on the set's size or the batching; another seed draws another set."""
    experiment = msd(tmp_path)
    recording = Recording()
    result = Tuner(experiment, evaluator=recording, batch_size=5).run(trials=4, samples=12)
    tuning_rows = recording.rows[:4]  # the 4 trials; then the defaults again, and the fresh set
    assert len({repr(r) for r in tuning_rows}) == 1
    assert [len(b["gyro_seed"]) for b in tuning_rows[0]] == [5, 5, 2]
    u = experiment.config.tune.uncertainty
    big, small = draw(u, 12, 3), draw(u, 5, 3)
    for name in big.physical:
        np.testing.assert_array_equal(big.physical[name][:5], small.physical[name])
    np.testing.assert_array_equal(big.values["disturbance_amplitude"][:5], small.values["disturbance_amplitude"])
    fresh = draw(u, 12, result.fresh_seed)
    assert not np.array_equal(fresh.physical["m"], big.physical["m"])
    assert recording.rows[-1][0]["physical"]["m"] == fresh.rows(range(5)).to_json()["physical"]["m"]


def test_reproducible(tmp_path):
    """The same seed gives the same trials and the same tuned values, twice; batching does not matter."""
    experiment = msd(tmp_path)
    a = Tuner(experiment).run(trials=4, samples=6)
    b = Tuner(experiment, batch_size=4).run(trials=4, samples=6)
    assert a.tuned == b.tuned
    assert [t["values"] for t in a.trials] == [t["values"] for t in b.trials]
    assert [t["objective"] for t in a.trials] == [t["objective"] for t in b.trials]
    assert a.fresh["tuned"].objective == b.fresh["tuned"].objective
    c = Tuner(experiment).run(trials=4, samples=6, seed=4)
    assert [t["values"] for t in c.trials][1:] != [t["values"] for t in a.trials][1:]


# ----------------------------------------------------------------------------- does it help
def test_small_tune_improves_p95_on_a_fresh_set(tmp_path):
    """8 trials x 12 samples on the mass-spring-damper (m, k +-20 %, unknown load, 10 um encoder).

    Measured (seed 3, fresh seed 4): P95 RMS error on the fresh set 4.3e-3 m with the spec's
    defaults (h 0.1 s, eps 0.02 s), about 2e-4 m tuned (h ~0.02-0.03 s): better by a factor > 10.
    Asserted: tuned <= half the default's (a factor 2 margin under the measured factor), constraints met.
    """
    experiment = msd(tmp_path)
    result = Tuner(experiment).run()
    default, tuned = result.fresh["default"], result.fresh["tuned"]
    assert result.trials[0]["values"] == result.default  # the defaults are the first trial
    assert tuned.objective <= 0.5 * default.objective, (tuned.objective, default.objective)
    assert tuned.percentiles["saturated_fraction"] <= 0.05
    assert tuned.observer_radius < 1.0


def test_constraints_respected(tmp_path):
    """A torque-chatter bound that the unconstrained optimum breaks: the tuned values meet it on the
    tuning set (checked with numpy on the per-sample metrics), and every trial called feasible does."""
    free = Tuner(msd(tmp_path)).run(trials=6, samples=8)
    chatter = free.tuning["tuned"].percentiles["torque_variation"]
    default_chatter = free.tuning["default"].percentiles["torque_variation"]
    bound = 0.5 * (chatter + default_chatter) if chatter > default_chatter else 0.9 * chatter
    result = Tuner(msd(tmp_path, f"torque_variation = {bound!r}")).run(trials=6, samples=8)
    best = result.tuning["tuned"]
    assert np.percentile(best.metrics["torque_variation"], 95) <= bound
    assert np.percentile(best.metrics["saturated_fraction"], 95) <= 0.05
    for t in result.trials:
        if t["feasible"]:
            assert t["percentiles"]["torque_variation"] <= bound
    assert any(not t["feasible"] for t in result.trials)  # the bound cut some candidates
    assert result.tuned != free.tuned


# ----------------------------------------------------------------------------- observer
@pytest.mark.parametrize("form", ["euler", "zoh", "current"])
def test_observer_spectral_radius(tmp_path, form):
    """The ESO error matrix's characteristic polynomial against (z - beta)^3 with beta = 1 - Ts/eps
    for euler (I + Ts (A - L C), A - L C having the triple eigenvalue -1/eps, codegen.observer.
    error_matrix) and beta = exp(-Ts/eps) for zoh and current (what they are designed for).

    Tolerances: the coefficients to 1e-9 (well conditioned); the spectral radius to 1e-4 relative,
    since a triple eigenvalue moves by about the cube root of the rounding in the matrix (measured
    2.5e-6 at eps 5 ms)."""
    experiment = lever(tmp_path, options=f'options = {{ discretisation = "{form}" }}')
    law, c = controller_for(experiment, 0)
    ts = experiment.config.sample_time
    assert np.max(np.abs(np.linalg.eigvals(observer.error_matrix(0.02)))) > 0  # the independent form exists
    for eps in (0.005, 0.02, 0.1):
        tunables = experiment.spec.tunable_values({**c.tunables, "observer_eps": eps, "sample_time": ts})
        beta = 1.0 - ts / eps if form == "euler" else math.exp(-ts / eps)
        matrix = observer_matrix(law, law.derived_values(tunables))
        np.testing.assert_allclose(np.poly(matrix), [1.0, -3 * beta, 3 * beta**2, -beta**3], atol=1e-9)
        assert observer_spectral_radius(law, tunables) == pytest.approx(abs(beta), rel=1e-4), (form, eps)
    # Ts 20 ms with eps 5 ms: forward Euler is past its stability edge (|1 - Ts/eps| = 3), the others not
    t = experiment.spec.tunable_values({**c.tunables, "observer_eps": 0.005, "sample_time": 0.02})
    radius = float(np.max(np.abs(np.linalg.eigvals(observer_matrix(law, law.derived_values(t))))))
    assert (radius > 1.0) == (form == "euler"), radius


@pytest.mark.slow
def test_lever_arm_example_improves_on_a_fresh_set_within_constraints():
    """The issue's case: the lever arm with r1 and r2 each +-20 %, the paper's disturbance with unknown
    amplitude and frequency, the 0.3 deg encoder, a noisy gyro (sim/tuning/examples/lever_arm_robust.toml),
    12 trials x 16 samples (seed 1; fresh set seed 2, 16 samples).

    Measured: P95 RMS error (after start-up) 4.21e-3 rad with the defaults (h 0.2 s, eps 0.02 s),
    1.72e-3 rad tuned (h 0.062 s, eps 0.042 s), i.e. 0.41 of the default's; saturated fraction 0,
    torque variation P95 10.9 N m/s (limit 20), ESO spectral radius 0.953. Asserted: tuned <= 0.7 of
    the default (margin for a different draw order of the sampler on another optuna version) and
    every constraint met on the fresh set.
    """
    from kappa.sim.tuning import EXAMPLES_DIR

    experiment = load_experiment(EXAMPLES_DIR / "lever_arm_robust.toml")
    result = Tuner(experiment).run(trials=12, samples=16)
    default, tuned = result.fresh["default"], result.fresh["tuned"]
    assert tuned.objective <= 0.7 * default.objective, (tuned.objective, default.objective)
    assert tuned.percentiles["saturated_fraction"] <= 0.05
    assert tuned.percentiles["torque_variation"] <= 20.0
    assert tuned.observer_radius < 1.0
