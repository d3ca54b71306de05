"""Running a resolved experiment: the objects it describes, the closed-loop runs and their metrics.

`run_experiment(experiment, kappa_backend)` builds, for every controller of the experiment, the
reference, the true plant, the disturbance and the sensors it runs against, and the controller
itself, then simulates and scores each run on the whole run and on the experiment's windows.

The kappa law is built through a *back end*, a callable (spec, tunables, options, label) ->
SampledController: for implementation "auto" the caller's `kappa_backend` (the Python reference
by default; the host tools pass the generated C for `kappa sil` and the board for `kappa pil`),
for "python" always the float64 reference, and for "float_c" / "fixed_c" the back ends the caller
lists in `implementations` (the generated C lives in the host layer, which sim does not import).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from kappa.codegen.controller import ControllerOptions
from kappa.sim import experiment_schema as schema
from kappa.sim.baselines import AdaptiveBackstepping, ArduinoPID, ModelBasedLaw, NMPC
from kappa.sim.disturbances import (
    BandLimitedNoise, Constant, Disturbance, NoDisturbance, SampledDisturbance, Sinusoid, StepDisturbance,
)
from kappa.sim.experiment import Experiment, read_columns
from kappa.sim.experiment_errors import ExperimentError
from kappa.sim.interfaces import SampledController
from kappa.sim.kappa_controller import KappaController
from kappa.sim.metrics import metric_key, run_metrics, window_metrics
from kappa.sim.motor import DCMotor
from kappa.sim.motor_drive import MotorDrive
from kappa.sim.plant import PlantModel
from kappa.sim.references import (
    Harmonic, PeriodicMultiSine, PointToPoint, Ramp, Reference, SampledReference, Step, TimeVarying,
)
from kappa.sim.sensors import Encoder, Gyro, SensorSuite
from kappa.sim.simulate import Trace, simulate

#: Builds the kappa law for a run: (spec, tunables, options, label) -> SampledController.
KappaBackend = Callable[..., SampledController]

#: The controller family today's JSON calls "controller" (kind -> family).
FAMILY = {"kappa": "kappa", "unconstrained": "model-law", "weighted": "model-law", "nominal": "model-law",
          "nmpc": "nmpc", "backstepping": "backstepping", "pid": "pid"}

#: Window names every result has besides the named ones.
WHOLE, AFTER_STARTUP = "whole", "after_startup"


def python_backend(spec, tunables, options, label) -> SampledController:
    """The float64 reference: the spec's CasADi step."""
    return KappaController(spec, tunables, options, label)


# ----------------------------------------------------------------------------- what a run is made of
@dataclass(frozen=True)
class RunPlan:
    """One run of an experiment: a controller with the plant and sensors it runs against."""

    label: str
    controller: object  # a schema controller model (resolved)
    tunables: dict[str, float]  # every tunable, sample_time included
    plant: schema.Plant
    sensors: schema.Sensors


def _merged(base, override, cls):
    if override is None:
        return base
    return cls(**{k: getattr(override, k) for k in type(override).model_fields if getattr(override, k) is not None})


def plans(experiment: Experiment) -> list[RunPlan]:
    cfg = experiment.config
    return [RunPlan(c.label, c, {**c.tunables, "sample_time": cfg.sample_time},
                    _merged(cfg.plant, c.plant, schema.Plant), _merged(cfg.sensors, c.sensors, schema.Sensors))
            for c in cfg.controllers]


def build_reference(cfg) -> Reference:
    if isinstance(cfg, schema.StepReference):
        return Step(cfg.amplitude, cfg.time)
    if isinstance(cfg, schema.RampReference):
        return Ramp(cfg.amplitude, cfg.start, cfg.ramp_time)
    if isinstance(cfg, schema.HarmonicReference):
        return Harmonic(cfg.amplitude, cfg.frequency_hz, cfg.offset, cfg.phase)
    if isinstance(cfg, schema.MultiSineReference):
        return PeriodicMultiSine(list(zip(cfg.amplitudes, cfg.frequencies_hz, cfg.phases)))
    if isinstance(cfg, schema.TimeVaryingReference):
        return TimeVarying(cfg.plateau, cfg.ramp_time, cfg.chirp_amplitude, cfg.f0_hz, cfg.f1_hz, cfg.sweep_time)
    if isinstance(cfg, schema.PointToPointReference):
        return PointToPoint(cfg.target, cfg.start_position, cfg.start, cfg.move_time)
    if isinstance(cfg, schema.CsvReference):
        from pathlib import Path

        t, r = read_columns(Path(cfg.file), (cfg.time_column, cfg.position_column), "reference.file")
        try:
            return SampledReference(t, r, cfg.smoothing, origin=Path(cfg.file).name)
        except ValueError as exc:
            raise ExperimentError(f"reference.file: {exc}") from None
    raise AssertionError(cfg)  # pragma: no cover


def build_disturbance(cfg, seeds: schema.Seeds, where: str = "plant.disturbance") -> Disturbance:
    if isinstance(cfg, schema.NoDisturbance):
        return NoDisturbance()
    if isinstance(cfg, schema.ConstantDisturbance):
        return Constant(cfg.value)
    if isinstance(cfg, schema.SineDisturbance):
        return Sinusoid(cfg.amplitude, cfg.omega_rad_s)
    if isinstance(cfg, schema.StepDisturbance):
        return StepDisturbance(cfg.amplitude, cfg.time)
    if isinstance(cfg, schema.NoiseDisturbance):
        return BandLimitedNoise(cfg.std, cfg.bandwidth_hz, seeds.disturbance, cfg.components)
    if isinstance(cfg, schema.CsvDisturbance):
        from pathlib import Path

        t, d = read_columns(Path(cfg.file), (cfg.time_column, cfg.value_column), f"{where}.file")
        try:
            return SampledDisturbance(t, d, origin=Path(cfg.file).name)
        except ValueError as exc:
            raise ExperimentError(f"{where}.file: {exc}") from None
    raise AssertionError(cfg)  # pragma: no cover


def build_sensors(cfg: schema.Sensors, seeds: schema.Seeds) -> SensorSuite:
    encoder = Encoder(cfg.encoder.resolution if isinstance(cfg.encoder, schema.QuantisedEncoder) else 0.0)
    gyro = None
    if isinstance(cfg.gyro, schema.RateGyro):
        gyro = Gyro(cfg.gyro.rate_hz, cfg.gyro.noise, seed=seeds.gyro, bias_rad_s=cfg.gyro.bias)
    return SensorSuite(encoder, gyro, cfg.measurement_delay)


def build_motor(cfg: schema.Plant) -> DCMotor | None:
    return None if cfg.motor is None else DCMotor(**cfg.motor.model_dump())


def build_plant(experiment: Experiment, cfg: schema.Plant) -> PlantModel:
    return PlantModel(experiment.spec, cfg.scale, cfg.set, motor=build_motor(cfg))


def kappa_options(cfg: schema.KappaOptions) -> ControllerOptions:
    limit = None if cfg.innovation_limit == "none" else cfg.innovation_limit
    return ControllerOptions(cfg.discretisation, cfg.model_assisted, cfg.velocity_source, limit).validate()


def sensors_used(cfg) -> str:
    """Which measurements a controller reads (the report and README say it per controller)."""
    if isinstance(cfg, schema.KappaLaw):
        return "encoder + gyro" if cfg.options.velocity_source == "gyro" else "encoder (ESO velocity)"
    if isinstance(cfg, schema.NmpcController):
        return "encoder + gyro (full state)"
    if isinstance(cfg, schema.PidController):
        return "encoder"
    velocity = getattr(cfg, "velocity", "gyro")
    return "encoder + gyro" if velocity == "gyro" else "encoder (differenced velocity)"


def build_controller(plan: RunPlan, experiment: Experiment, reference: Reference, kappa_backend: KappaBackend,
                     implementations: dict[str, KappaBackend], where: str) -> SampledController:
    spec, c, t = experiment.spec, plan.controller, plan.tunables
    try:
        if isinstance(c, schema.KappaLaw):
            options = kappa_options(c.options)
            if c.implementation == "auto":
                backend = kappa_backend
            elif c.implementation == "python":
                backend = python_backend
            elif c.implementation in implementations:
                backend = implementations[c.implementation]
            else:
                raise ExperimentError(f"{where}.implementation: {c.implementation!r} needs the generated C, built by"
                                      " the host tools; allowed here: 'auto', 'python' (run it with kappa sim or"
                                      " kappa sil)")
            return backend(spec, t, options, plan.label)
        if isinstance(c, (schema.UnconstrainedLaw, schema.WeightedLaw, schema.NominalLaw)):
            mode = {"unconstrained": "unconstrained", "weighted": "weighted", "nominal": "constrained"}[c.kind]
            return ModelBasedLaw(spec, t, mode=mode, velocity=c.velocity, velocity_cutoff_hz=c.velocity_cutoff_hz,
                                 label=plan.label)
        if isinstance(c, schema.NmpcController):
            return NMPC(spec, reference, t, sample_time=t["sample_time"], horizon=c.horizon,
                        control_horizon=c.control_horizon, solver=c.solver, model=dict(c.model) or "nominal",
                        tracking_weight=c.tracking_weight,
                        input_weight=c.input_weight, label=plan.label)
        if isinstance(c, schema.BacksteppingController):
            return AdaptiveBackstepping(spec, t, c1=c.c1, c2=c.c2, theta_gain=c.theta_gain, p_gain=c.p_gain,
                                        theta_bounds=tuple(c.theta_bounds), p_ratio_bounds=tuple(c.p_ratio_bounds),
                                        velocity=c.velocity, velocity_cutoff_hz=c.velocity_cutoff_hz,
                                        label=plan.label)
        if isinstance(c, schema.PidController):
            cutoff = None if c.derivative_cutoff_hz == "none" else c.derivative_cutoff_hz
            return ArduinoPID(spec, t, kp=c.kp, ki=c.ki, kd=c.kd, integral_pole=c.integral_pole,
                              derivative_cutoff_hz=cutoff, label=plan.label)
    except ValueError as exc:  # a setting the controller refuses (ParameterError included)
        if isinstance(exc, ExperimentError):
            raise
        raise ExperimentError(f"{where}: {exc}") from None
    raise AssertionError(c)  # pragma: no cover


def check_reference(experiment: Experiment) -> None:
    """Refuse a reference that leaves the spec's position, velocity or acceleration range."""
    cfg = experiment.config
    reference = build_reference(cfg.reference)
    duration = cfg.duration
    if isinstance(reference, SampledReference):
        lo, hi = reference.span
        if lo > 1e-9 or hi < duration - 1e-9:
            raise ExperimentError(f"reference.file: the samples cover [{lo:g}, {hi:g}] s; allowed: samples covering"
                                  f" the run, [0, {duration:g}] s")
    try:
        reference.check_ranges(experiment.spec, duration, min(cfg.sample_time, 1e-3))
    except ValueError as exc:
        raise ExperimentError(f"reference: {exc}; allowed: a reference within the spec's ranges") from None


# ----------------------------------------------------------------------------- results
def _json_numbers(values: dict) -> dict:
    """NaN (a settling time never reached) and inf (a diverged run) are not JSON: they become null."""
    out = {}
    for k, v in values.items():
        if isinstance(v, dict):
            out[k] = _json_numbers(v)
        else:
            out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
    return out


@dataclass
class Run:
    """One closed-loop run of an experiment and its metrics (whole run and windows)."""

    label: str
    controller_kind: str  # the family: "kappa", "model-law", "nmpc", "backstepping", "pid"
    trace: Trace
    metrics: dict[str, float]
    kind: str = ""  # the experiment's controller kind
    implementation: str = ""
    tunables: dict[str, float] = field(default_factory=dict)
    windows: dict[str, dict[str, float]] = field(default_factory=dict)
    sensors_used: str = ""
    units: dict[str, str] = field(default_factory=dict)

    def metric(self, base: str, window: str = WHOLE) -> float:
        """A metric by unit-free name (rms_error, peak_torque, ...), on the whole run or a window."""
        key = metric_key(base, self.units or None)
        return self.metrics[key] if window == WHOLE and key in self.metrics else self.windows[window][key]

    def to_json(self) -> dict:
        return {"label": self.label, "controller": self.controller_kind, "kind": self.kind,
                "implementation": self.implementation, "sensors_used": self.sensors_used,
                **_json_numbers(self.metrics), "windows": _json_numbers(self.windows),
                "conditions": dict(self.trace.meta)}


@dataclass
class ExperimentResult:
    """The runs of one experiment, the claims checked on them, and the experiment itself."""

    name: str
    title: str
    runs: list[Run]
    experiment: Experiment | None = None
    claims: list = field(default_factory=list)
    settings: dict[str, float | str] = field(default_factory=dict)

    def run(self, label: str) -> Run:
        for r in self.runs:
            if r.label == label:
                return r
        raise KeyError(label)

    @property
    def units(self) -> dict[str, str]:
        return self.experiment.units if self.experiment else {"position": "rad", "velocity": "rad/s", "torque": "N m"}

    @property
    def torque_limit(self) -> float:
        return self.experiment.spec.tunable("torque_limit").default

    def window_label(self, name: str) -> str:
        if name == WHOLE:
            return "whole run"
        if self.runs and name in self.runs[0].windows:
            w = self.runs[0].windows[name]
            return (f"after start-up, t >= {w['from_s']:g} s" if name == AFTER_STARTUP
                    else f"{name}, {w['from_s']:g} <= t <= {w['to_s']:g} s")
        return name

    def to_json(self) -> dict:
        spec = self.experiment.spec if self.experiment else None
        return {
            "scenario": self.name,
            "title": self.title,
            "settings": self.settings,
            "units": self.units,
            "spec": {"name": spec.name, "hash": spec.hash} if spec else None,
            "runs": [r.to_json() for r in self.runs],
            "claims": [c.to_json() for c in self.claims],
            "experiment": self.experiment.echo() if self.experiment else None,
        }


def windows_of(experiment: Experiment) -> dict[str, tuple[float, float]]:
    cfg = experiment.config
    windows = {WHOLE: (0.0, cfg.duration)}
    if cfg.windows.startup is not None:
        windows[AFTER_STARTUP] = (cfg.windows.startup, cfg.duration)
    windows.update({name: (t0, t1) for name, (t0, t1) in cfg.windows.named.items()})
    return windows


def settings_of(experiment: Experiment) -> dict[str, float]:
    """Today's "settings": the experiment's h, eps, sample time and duration."""
    cfg, spec = experiment.config, experiment.spec
    return {"h": cfg.tunables.get("prediction_time", spec.tunable("prediction_time").default),
            "eps": cfg.tunables.get("observer_eps", spec.tunable("observer_eps").default),
            "ts": cfg.sample_time, "duration": cfg.duration}


def run_plan(plan: RunPlan, experiment: Experiment, kappa_backend: KappaBackend | None = None,
             implementations: dict[str, KappaBackend] | None = None, progress: bool = False,
             auto_implementation: str = "python", where: str = "controllers") -> Run:
    """Simulate one run and score it."""
    cfg = experiment.config
    reference = build_reference(cfg.reference)
    controller = build_controller(plan, experiment, reference, kappa_backend or python_backend,
                                  implementations or {}, where)
    plant = plan.plant
    model = build_plant(experiment, plant)
    if model.motor is not None:
        controller = MotorDrive(controller, model.motor)   # the board's motor stage
    trace = simulate(controller, model, reference, cfg.duration,
                     build_sensors(plan.sensors, cfg.seeds), disturbance=build_disturbance(plant.disturbance, cfg.seeds),
                     x0=(plant.initial_state[0], plant.initial_state[1]), actuation_delay_s=plant.actuation_delay,
                     progress=progress, label=plan.label, substeps=plant.substeps)
    units = experiment.units
    limit = plan.tunables["torque_limit"]
    c = plan.controller
    implementation = ""
    if isinstance(c, schema.KappaLaw):
        implementation = auto_implementation if c.implementation == "auto" else c.implementation
    return Run(
        plan.label, FAMILY[c.kind], trace, run_metrics(trace, limit, units), kind=c.kind,
        implementation=implementation, tunables=dict(plan.tunables),
        windows={name: window_metrics(trace, limit, t0, t1, units) for name, (t0, t1) in windows_of(experiment).items()},
        sensors_used=sensors_used(c), units=units,
    )


def run_experiment(experiment: Experiment, kappa_backend: KappaBackend | None = None,
                   implementations: dict[str, KappaBackend] | None = None, progress: bool = False,
                   auto_implementation: str = "python") -> ExperimentResult:
    """Run every controller of `experiment` and check its claims (if it names a claim set)."""
    from kappa.sim.claims import CLAIM_SETS

    runs = [run_plan(plan, experiment, kappa_backend, implementations, progress, auto_implementation,
                     f"controllers[{i}]")
            for i, plan in enumerate(plans(experiment))]
    result = ExperimentResult(experiment.name, experiment.title, runs, experiment, settings=settings_of(experiment))
    if experiment.config.claims:
        result.claims = CLAIM_SETS[experiment.config.claims](result)
    return result
