"""Many Monte Carlo samples of one kappa-law run at once: the batch twin of `sim.simulate`.

Why CasADi's `Function.map` and not a numpy rewrite: the controller step and the plant's RK4
period are the very CasADi Functions `kappa sim` evaluates one sample at a time; mapped over the
sample axis (one column per sample, evaluated serially in one call through the buffer interface),
every column runs the same instruction sequence as the scalar call, so a batch row equals the
scalar run of that sample without a second implementation of the law, the ESO or the plant to
keep in step. Only the plant's physical values become an input (one column per sample) instead of
constants folded in at build time, which can change the last bit of a product folded in a
different order; the tests compare batch and scalar to 1e-12 (relative) for that reason and find
them equal bit for bit. The mapped Functions run on CasADi's virtual machine, or (the default
where a C compiler is found) compiled by `sim.tuning.compiled`, about five times faster, with the
same bits.

Semantics (those of `sim.simulate` and `sim.sensors`): samples at k Ts; the encoder rounds to the
nearest count (half to even, as Python's round); the gyro is sampled at its rate and held, with
Gaussian noise from each sample's own `default_rng(seed)`; measurement and actuation delays are
whole samples (the first reading repeats, the plant gets 0 until the first command arrives); the
plant integrates one period by RK4 with the torque held and the disturbance evaluated at the
stage times. A sample whose state becomes non-finite is marked diverged at that time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from kappa.codegen.controller import Controller, ControllerOptions
from kappa.sim import experiment_schema as schema
from kappa.sim.experiment import Experiment
from kappa.sim.experiment_run import build_disturbance, build_reference, kappa_options, plans
from kappa.sim.plant import default_substeps, rk4_substeps
from kappa.sim.sensors import whole_samples
from kappa.sim.tuning.samples import MonteCarloSet


@dataclass
class BatchTrace:
    """Arrays of shape (steps, samples): true position, commanded torque; t and r are (steps,)."""

    t: np.ndarray
    r: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    y: np.ndarray
    u: np.ndarray
    diverged: np.ndarray  # (samples,) bool

    @property
    def error(self) -> np.ndarray:
        return self.x1 - self.r[:, None]


class _Buffered:
    """A Function evaluated through CasADi's buffer interface on preallocated float64 arrays."""

    def __init__(self, function: ca.Function, args: list[np.ndarray], results: list[np.ndarray]) -> None:
        self.args, self.results = args, results
        self._buffer, self._trigger = function.buffer()
        for i, a in enumerate(args):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(results):
            self._buffer.set_res(i, memoryview(a))

    def __call__(self) -> None:
        self._trigger()


def _disturbance_expression(cfg, seeds: schema.Seeds, t, amplitude, omega):
    """d(t) with the amplitude (a constant's value) and a sine's omega as symbols, else as built."""
    if isinstance(cfg, schema.SineDisturbance):
        return amplitude * ca.sin(omega * t)
    if isinstance(cfg, schema.ConstantDisturbance):
        return amplitude + 0.0 * t
    if isinstance(cfg, schema.StepDisturbance):
        return ca.if_else(t >= float(cfg.time), amplitude, 0.0)
    return build_disturbance(cfg, seeds).expression(t)


def _disturbance_defaults(cfg) -> tuple[float, float]:
    amplitude = getattr(cfg, "value", None) if isinstance(cfg, schema.ConstantDisturbance) else getattr(
        cfg, "amplitude", 0.0)
    return float(amplitude or 0.0), float(getattr(cfg, "omega_rad_s", 0.0))


def period_function(experiment: Experiment, plant: schema.Plant, seeds: schema.Seeds, sample_time: float) -> ca.Function:
    """(x[2], u, t0, p, amplitude, omega) -> x_next: `PlantModel.one_period` with p and d's numbers as inputs."""
    spec = experiment.spec
    cfg = plant.disturbance
    kind = build_disturbance(cfg, seeds)
    sym = kind.symbol_type
    x0, u, t0 = sym.sym("x", 2), sym.sym("u"), sym.sym("t0")
    p = sym.sym("p", len(spec.physical))
    amplitude, omega = sym.sym("amplitude"), sym.sym("omega")
    rhs_fn = spec.plant_function()
    substeps = default_substeps(sample_time) if plant.substeps is None else int(plant.substeps)
    dt = sample_time / substeps

    def rhs(x, t):
        return rhs_fn(x, u, _disturbance_expression(cfg, seeds, t, amplitude, omega), p)

    x = rk4_substeps(rhs, x0, t0, dt, substeps)   # the same expression as PlantModel's period
    return ca.Function("batch_period", [x0, u, t0, p, amplitude, omega], [x])


_CONTROLLERS: dict[tuple, Controller] = {}


def _controller(spec, options: ControllerOptions) -> Controller:
    """Controllers are built once per (spec, options) in a process: building one costs ~0.1 s."""
    key = (spec.hash, options)
    if key not in _CONTROLLERS:
        if len(_CONTROLLERS) > 32:
            _CONTROLLERS.clear()
        _CONTROLLERS[key] = Controller(spec, options)
    return _CONTROLLERS[key]


def controller_for(experiment: Experiment, index: int, innovation_limit=None) -> tuple[Controller, schema.KappaLaw]:
    c = experiment.config.controllers[index]
    if not isinstance(c, schema.KappaLaw):
        raise ValueError(f"controllers[{index}] is a {c.kind!r} controller; kappa tune tunes the kappa law")
    options = kappa_options(c.options)
    if innovation_limit is not None:
        options = ControllerOptions(options.discretisation, options.model_assisted, options.velocity_source,
                                    float(innovation_limit)).validate()
    return _controller(experiment.spec, options), c


_FUNCTIONS: dict[tuple, ca.Function] = {}


def _cached(key: tuple, build) -> ca.Function:
    """Mapped Functions by what they depend on: building the RK4 period costs more than a short batch."""
    if key not in _FUNCTIONS:
        if len(_FUNCTIONS) > 64:
            _FUNCTIONS.clear()
        _FUNCTIONS[key] = build()
    return _FUNCTIONS[key]


def _gyro_ticks(t: np.ndarray, rate_hz: float | None) -> np.ndarray:
    """Which control samples take a fresh gyro reading (sim.sensors.Gyro.read's schedule)."""
    if rate_hz is None:
        return np.ones(len(t), dtype=bool)
    ticks = np.zeros(len(t), dtype=bool)
    due = 0.0
    period = 1.0 / rate_hz
    for k, tk in enumerate(t.tolist()):
        if tk >= due - 1e-9:
            ticks[k] = True
            due = (math.floor(tk / period + 1e-9) + 1) * period
    return ticks


def padded_size(m: int) -> int:
    """Batches run at a power of two >= m (at least 8) when compiled: few sizes, few compiles."""
    size = 8
    while size < m:
        size *= 2
    return size


def simulate_batch(experiment: Experiment, samples: MonteCarloSet, controller: int,
                   tunables: dict[str, float] | None = None, innovation_limit: float | None = None,
                   compile: bool | None = None) -> BatchTrace:
    """Run the kappa controller `controller` of `experiment` on every sample of `samples` at once.

    tunables replace the controller's own (what a candidate of the search changes);
    innovation_limit replaces its option. Row i equals `sample_experiment(..., i, ...)` run by
    `run_experiment` (see the module docstring for how closely). compile: the mapped Functions as
    machine code (sim.tuning.compiled; None: when a C compiler is there), the batch padded to
    `padded_size` with copies of its first sample (dropped from the result).
    """
    from kappa.sim.tuning import compiled as native

    use_native = native.compiler() is not None if compile is None else bool(compile)
    if use_native and samples.size != padded_size(samples.size):
        pad = list(range(samples.size)) + [0] * (padded_size(samples.size) - samples.size)
        full = simulate_batch(experiment, samples.rows(pad), controller, tunables, innovation_limit, True)
        k = samples.size
        return BatchTrace(full.t, full.r, full.x1[:, :k], full.x2[:, :k], full.y[:, :k], full.u[:, :k],
                          full.diverged[:k])
    cfg = experiment.config
    spec = experiment.spec
    law, c = controller_for(experiment, controller, innovation_limit)
    plan = plans(experiment)[controller]  # the controller's own plant and sensors, merged as kappa sim does
    plant_cfg, sensors_cfg = plan.plant, plan.sensors
    m = samples.size
    values = spec.tunable_values({**c.tunables, **(tunables or {}), "sample_time": cfg.sample_time})
    ts = float(values["sample_time"])
    n = int(round(cfg.duration / ts)) + 1
    t = np.arange(n) * ts
    r, rd, rdd = build_reference(cfg.reference).evaluate(t)

    # per-sample plant values, computed as PlantModel does: set value, or nominal x scale
    columns = []
    for q in spec.physical:
        if q.name in plant_cfg.set:
            base = np.full(m, float(plant_cfg.set[q.name]))
            if q.name in samples.physical:
                base = float(plant_cfg.set[q.name]) * samples.physical[q.name]
            columns.append(base)
        else:
            scale = np.full(m, float(plant_cfg.scale.get(q.name, 1.0)))
            if q.name in samples.physical:
                scale = plant_cfg.scale.get(q.name, 1.0) * samples.physical[q.name]
            columns.append(q.value * scale)
    p = np.ascontiguousarray(np.column_stack(columns))  # (m, np): column-major (np, m) for CasADi
    a0, w0 = _disturbance_defaults(plant_cfg.disturbance)
    amplitude = np.ascontiguousarray(samples.values.get("disturbance_amplitude", np.full(m, a0)), dtype=float)
    omega = np.ascontiguousarray(samples.values.get("disturbance_omega", np.full(m, w0)), dtype=float)

    # sensors
    encoder_default = sensors_cfg.encoder.resolution if isinstance(sensors_cfg.encoder, schema.QuantisedEncoder) else 0.0
    resolution = samples.values.get("encoder_resolution", np.full(m, float(encoder_default)))
    quantised = resolution > 0.0
    safe_q = np.where(quantised, resolution, 1.0)
    gyro_cfg = sensors_cfg.gyro if isinstance(sensors_cfg.gyro, schema.RateGyro) else None
    ticks = _gyro_ticks(t, gyro_cfg.rate_hz) if gyro_cfg else np.zeros(n, dtype=bool)
    tick_index = np.cumsum(ticks) - 1  # which reading is held at sample k
    if gyro_cfg:
        noise_std = samples.values.get("gyro_noise", np.full(m, float(gyro_cfg.noise)))
        noise = np.zeros((int(ticks.sum()), m))
        for i in range(m):
            if noise_std[i] > 0.0:
                noise[:, i] = np.random.default_rng(int(samples.gyro_seed[i])).normal(0.0, noise_std[i], noise.shape[0])
        bias = float(gyro_cfg.bias)
    delay_m = np.array([whole_samples(d, ts) for d in samples.values.get(
        "measurement_delay", np.full(m, sensors_cfg.measurement_delay))], dtype=int)
    delay_a = np.array([whole_samples(d, ts) for d in samples.values.get(
        "actuation_delay", np.full(m, plant_cfg.actuation_delay))], dtype=int)
    cols = np.arange(m)

    # mapped Functions on buffers
    build = native.compiled if use_native else (lambda f: f)
    step = _cached(("step", spec.hash, law.options, m, use_native),
                   lambda: build(law.step.map("kappa_step_batch", "serial", m, [3, 4, 5, 6], [])))  # r, rd, rdd, derived shared
    derived = np.ascontiguousarray(law.derived_values(values), dtype=float)
    state = np.zeros((m, 3))
    y_in, gyro_in = np.zeros(m), np.zeros(m)
    ref_in = [np.zeros(1), np.zeros(1), np.zeros(1)]
    u_out, kappa_out, u_unc_out = np.zeros(m), np.zeros(m), np.zeros(m)
    next_out, est_out = np.zeros((m, 3)), np.zeros((m, 3))
    controller_call = _Buffered(step, [state, y_in, gyro_in, *ref_in, derived],
                                [u_out, kappa_out, next_out, u_unc_out, est_out])
    key = ("period", spec.hash, plant_cfg.disturbance.model_dump_json(), cfg.seeds.disturbance, plant_cfg.substeps, ts, m,
           use_native)
    period = _cached(key, lambda: build(period_function(experiment, plant_cfg, cfg.seeds, ts).map(
        "period_batch", "serial", m, [2], [])))
    x = np.zeros((m, 2))
    u_in, t0_in, x_next = np.zeros(m), np.zeros(1), np.zeros((m, 2))
    plant_call = _Buffered(period, [x, u_in, t0_in, p, amplitude, omega], [x_next])

    x1s, x2s, ys, us = (np.full((n, m), np.nan) for _ in range(4))
    readings_y = np.zeros((n, m))
    readings_g = np.zeros((n, m))
    x[:, 0], x[:, 1] = plant_cfg.initial_state
    diverged = np.zeros(m, dtype=bool)
    held = np.zeros(m)
    for k in range(n):
        angle, rate = x[:, 0], x[:, 1]
        readings_y[k] = np.where(quantised, safe_q * np.round(angle / safe_q), angle)
        if gyro_cfg:
            if ticks[k]:
                held = rate + noise[tick_index[k]]
                if bias:
                    held = held + bias
            readings_g[k] = held
        source = np.maximum(k - delay_m, 0)
        y_in[:] = readings_y[source, cols]
        gyro_in[:] = readings_g[source, cols]
        if k == 0:
            state[:] = 0.0
            state[:, 0] = y_in
        ref_in[0][0], ref_in[1][0], ref_in[2][0] = r[k], rd[k], rdd[k]
        controller_call()
        state[:] = next_out
        x1s[k], x2s[k], ys[k], us[k] = angle, rate, y_in, u_out
        if k + 1 < n:
            late = k - delay_a
            u_in[:] = np.where(late >= 0, us[np.maximum(late, 0), cols], 0.0)
            t0_in[0] = t[k]
            plant_call()
            x[:] = x_next
            bad = ~np.isfinite(x).all(axis=1)
            if bad.any():
                diverged |= bad
                x[bad] = np.nan
    return BatchTrace(t, r, x1s, x2s, ys, us, diverged)
