"""The experiment file's schema: every key, its type and what values it allows.

Declared with pydantic (v2) models rather than a JSON Schema because one declaration gives three
things an experiment needs: validation whose errors carry the key path (`loc`), typed immutable
objects that code builds runs from (what `kappa identify` and `kappa tune` will construct and
vary programmatically), and a dump of the resolved experiment that validates again to the same
objects (the `--json` echo). Tagged unions on `kind` make an error name the chosen kind's own
keys, where jsonschema's oneOf would say only "is not valid under any of the given schemas".

All models forbid unknown keys and are strict (a string is not a number; an integer is a
number). Numbers must be finite. Position-like values are in the spec's units, multiplied by the
file's `position_scale` (see `sim.experiment`); a value left out (None) follows from the spec
when the experiment is resolved. Lists of names (REFERENCE_KINDS, ...) are what error messages
offer as allowed.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field

Number = float
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Seconds = Annotated[float, Field(ge=0)]
Seed = Annotated[int, Field(ge=0, lt=2**63)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True,
                              protected_namespaces=())


# ----------------------------------------------------------------------------- references
class StepReference(Strict):
    """r = amplitude from `time` on, 0 before."""

    kind: Literal["step"]
    amplitude: Number | None = None  # default: the paper's 1 rad, scaled to the spec's range
    time: Seconds = 0.0


class RampReference(Strict):
    """r rises linearly from 0 at `start` to `amplitude` at start + ramp_time, then holds."""

    kind: Literal["ramp"]
    amplitude: Number | None = None  # default: 1 rad, scaled
    start: Seconds = 0.0
    ramp_time: Positive = 1.0


class HarmonicReference(Strict):
    """r = offset + amplitude sin(2 pi frequency_hz t + phase)."""

    kind: Literal["harmonic"]
    amplitude: Number | None = None  # default: 1 rad, scaled
    frequency_hz: Positive = 0.2
    offset: Number = 0.0
    phase: Number = 0.0  # [rad]


class MultiSineReference(Strict):
    """r = sum_i amplitudes[i] sin(2 pi frequencies_hz[i] t + phases[i]) (the paper's periodic path)."""

    kind: Literal["multisine"]
    amplitudes: list[Number] | None = None  # default: the paper's 0.5, 0.25 rad, scaled
    frequencies_hz: Annotated[list[Positive], Field(min_length=1)] = [0.2, 0.5]
    phases: list[Number] | None = None  # [rad], default all 0


class TimeVaryingReference(Strict):
    """The paper's time-varying path: a smooth plateau plus a chirp (sim.references.TimeVarying)."""

    kind: Literal["time_varying"]
    plateau: Number | None = None  # default: 1 rad, scaled
    chirp_amplitude: Number | None = None  # default: 0.3 rad, scaled
    ramp_time: Positive = 3.0
    f0_hz: NonNegative = 0.05
    f1_hz: NonNegative = 0.4
    sweep_time: Positive = 10.0


class PointToPointReference(Strict):
    """A smooth (quintic) move from `start_position` to `target` over [start, start + move_time]."""

    kind: Literal["point_to_point"]
    target: Number | None = None  # default: 1 rad, scaled
    start_position: Number = 0.0
    start: Seconds = 0.0
    move_time: Positive = 1.0


class CsvReference(Strict):
    """Samples (t, r) from a CSV file with a header; r' and r'' from a cubic smoothing spline."""

    kind: Literal["csv"]
    file: str  # relative to the experiment file
    time_column: str = "t"
    position_column: str = "r"
    smoothing: NonNegative | None = None  # the spline's lam; None: by generalised cross-validation


Reference = Annotated[
    Union[StepReference, RampReference, HarmonicReference, MultiSineReference, TimeVaryingReference,
          PointToPointReference, CsvReference],
    Field(discriminator="kind"),
]
REFERENCE_KINDS = ("step", "ramp", "harmonic", "multisine", "time_varying", "point_to_point", "csv")


# ----------------------------------------------------------------------------- disturbances
class NoDisturbance(Strict):
    kind: Literal["none"]


class ConstantDisturbance(Strict):
    kind: Literal["constant"]
    value: Number  # [position unit/s^2]


class SineDisturbance(Strict):
    """d = amplitude sin(omega_rad_s t): the paper's 0.3 sin(0.5 t) rad/s^2 by default."""

    kind: Literal["sine"]
    amplitude: Number | None = None  # default: 0.3 rad/s^2, scaled
    omega_rad_s: Positive = 0.5


class StepDisturbance(Strict):
    kind: Literal["step"]
    amplitude: Number
    time: Seconds = 0.0


class NoiseDisturbance(Strict):
    """Band-limited noise (a random-phase multisine, sim.disturbances.BandLimitedNoise); seed from seeds.disturbance."""

    kind: Literal["noise"]
    std: NonNegative
    bandwidth_hz: Positive
    components: Annotated[int, Field(ge=1, le=4096)] = 64


class CsvDisturbance(Strict):
    kind: Literal["csv"]
    file: str
    time_column: str = "t"
    value_column: str = "d"


Disturbance = Annotated[
    Union[NoDisturbance, ConstantDisturbance, SineDisturbance, StepDisturbance, NoiseDisturbance, CsvDisturbance],
    Field(discriminator="kind"),
]
DISTURBANCE_KINDS = ("none", "constant", "sine", "step", "noise", "csv")


# ----------------------------------------------------------------------------- plant and sensors
def _motor_default(name: str):
    from kappa.sim.motor import DCMotor

    return getattr(DCMotor(), name)


class Motor(Strict):
    """The DC motor and H-bridge in front of the plant (sim.motor.DCMotor): the plant then takes
    the board's duty, and every controller runs behind the board's motor stage (sim.motor_drive:
    the law's bounds are the tighter of the declared ones and what the motor can deliver). Values
    default to the board's motor_* parameters; duty_limit to the UNO's PWM full scale 799/800."""

    torque_constant: Positive = _motor_default("torque_constant")  # Kt [N m/A]
    resistance: Positive = _motor_default("resistance")  # [ohm]
    supply_voltage: Positive = _motor_default("supply_voltage")  # [V]
    gear_ratio: Positive = _motor_default("gear_ratio")  # arm torque / motor torque
    backemf: bool = _motor_default("backemf")  # the board compensates the back-EMF
    duty_limit: Annotated[float, Field(gt=0, le=1)] = _motor_default("duty_limit")


class Plant(Strict):
    """The true plant: the spec's model with parameters changed by name."""

    # every parameter the spec declares uncertain at the upper or lower edge of its band
    uncertain: Literal["nominal", "upper", "lower"] = "nominal"
    scale: dict[str, Positive] = {}  # multiplies the nominal value (after `uncertain`)
    set: dict[str, Number] = {}  # replaces the nominal value outright
    initial_state: Annotated[list[Number], Field(min_length=2, max_length=2)] = [0.0, 0.0]
    actuation_delay: Seconds = 0.0
    substeps: Annotated[int, Field(ge=1, le=1000)] | None = None  # RK4 steps per sample
    disturbance: Disturbance = NoDisturbance(kind="none")
    motor: Motor | None = None  # None: the torque reaches the plant as commanded (ideal actuator)


class PerfectEncoder(Strict):
    kind: Literal["perfect"]


class QuantisedEncoder(Strict):
    """Rounds to the nearest count: give `resolution` [position unit] or counts_per_revolution (rad only)."""

    kind: Literal["quantised"]
    resolution: Positive | None = None
    counts_per_revolution: Annotated[int, Field(ge=1)] | None = None


Encoder = Annotated[Union[PerfectEncoder, QuantisedEncoder], Field(discriminator="kind")]


class NoGyro(Strict):
    kind: Literal["none"]


class RateGyro(Strict):
    """Sampled at rate_hz and held (every control sample if left out), with noise and bias."""

    kind: Literal["rate"]
    rate_hz: Positive | None = None
    noise: NonNegative = 0.0  # standard deviation [position unit/s]
    bias: Number = 0.0  # [position unit/s]


Gyro = Annotated[Union[NoGyro, RateGyro], Field(discriminator="kind")]


class Sensors(Strict):
    encoder: Encoder = PerfectEncoder(kind="perfect")
    gyro: Gyro = RateGyro(kind="rate")
    measurement_delay: Seconds = 0.0


class PlantOverride(Strict):
    """A controller's own plant: each key given replaces the experiment's."""

    uncertain: Literal["nominal", "upper", "lower"] | None = None
    scale: dict[str, Positive] | None = None
    set: dict[str, Number] | None = None
    initial_state: Annotated[list[Number], Field(min_length=2, max_length=2)] | None = None
    actuation_delay: Seconds | None = None
    substeps: Annotated[int, Field(ge=1, le=1000)] | None = None
    disturbance: Disturbance | None = None
    motor: Motor | None = None


class SensorsOverride(Strict):
    encoder: Encoder | None = None
    gyro: Gyro | None = None
    measurement_delay: Seconds | None = None


# ----------------------------------------------------------------------------- controllers
Velocity = Literal["gyro", "difference"]


class ControllerBase(Strict):
    label: str | None = None  # default: the kind; may use {tunable} fields, e.g. "h={prediction_time:g}"
    tunables: dict[str, Number] = {}  # over the experiment's tunables
    sweep: dict[str, Annotated[list[Number], Field(min_length=1)]] = {}  # one run per value (product)
    plant: PlantOverride | None = None
    sensors: SensorsOverride | None = None


class KappaOptions(Strict):
    discretisation: Literal["current", "zoh", "euler"] = "current"
    model_assisted: bool = False
    velocity_source: Literal["observer", "gyro"] = "observer"
    innovation_limit: Positive | Literal["none"] = 0.05  # [position unit]; "none": the paper's ESO


class KappaLaw(ControllerBase):
    """The kappa law with its ESO. implementation "auto": the command decides (sim: float64 Python,
    sil: the generated C, pil: the firmware on the board)."""

    kind: Literal["kappa"]
    implementation: Literal["auto", "python", "float_c", "fixed_c"] = "auto"
    options: KappaOptions = KappaOptions()


class UnconstrainedLaw(ControllerBase):
    """Eq. 12 with the nominal model, not clamped (fig. 3)."""

    kind: Literal["unconstrained"]
    velocity: Velocity = "gyro"
    velocity_cutoff_hz: Positive = 10.0


class WeightedLaw(ControllerBase):
    """Eq. 10 with the fixed weight w = tunable control_weight, nominal model, not clamped."""

    kind: Literal["weighted"]
    velocity: Velocity = "gyro"
    velocity_cutoff_hz: Positive = 10.0


class NominalLaw(ControllerBase):
    """The constrained law (eq. 21) with the nominal model in place of the ESO (fig. 12's "without ESO")."""

    kind: Literal["nominal"]
    velocity: Velocity = "gyro"
    velocity_cutoff_hz: Positive = 10.0


class NmpcController(ControllerBase):
    kind: Literal["nmpc"]
    solver: Literal["sqpmethod", "ipopt"] = "sqpmethod"  # sqpmethod with qrqp, or ipopt
    model: dict[str, Number] = {}  # physical values of the NMPC's model by name; empty: the nominal ones
    horizon: Annotated[int, Field(ge=1, le=200)] = 10
    control_horizon: Annotated[int, Field(ge=1, le=200)] = 5
    tracking_weight: Positive = 1.0
    input_weight: NonNegative | None = None  # default: tunable control_weight + 1e-6


class BacksteppingController(ControllerBase):
    kind: Literal["backstepping"]
    c1: Positive | None = None  # default: matched to the law's natural frequency sqrt(2)/h
    c2: Positive | None = None
    theta_gain: NonNegative = 2.0
    p_gain: NonNegative = 1e-3
    theta_bounds: Annotated[list[Number], Field(min_length=2, max_length=2)] = [-2.0, 4.0]
    p_ratio_bounds: Annotated[list[Positive], Field(min_length=2, max_length=2)] = [0.25, 4.0]
    velocity: Velocity = "gyro"
    velocity_cutoff_hz: Positive = 10.0


class PidController(ControllerBase):
    kind: Literal["pid"]
    kp: Number | None = None  # default: placed at the law's poles plus one at -1/h
    ki: Number | None = None
    kd: Number | None = None
    integral_pole: Positive | None = None
    derivative_cutoff_hz: Positive | Literal["none"] = 10.0


Controller = Annotated[
    Union[KappaLaw, UnconstrainedLaw, WeightedLaw, NominalLaw, NmpcController, BacksteppingController,
          PidController],
    Field(discriminator="kind"),
]
CONTROLLER_KINDS = ("kappa", "unconstrained", "weighted", "nominal", "nmpc", "backstepping", "pid")


# ----------------------------------------------------------------------------- tuning (kappa tune)
class UniformDistribution(Strict):
    """Every value in [low, high] equally likely."""

    kind: Literal["uniform"]
    low: Number
    high: Number


class NormalDistribution(Strict):
    """Gaussian; draws of a quantity that cannot be negative are clipped at 0 (see sim.tuning.samples)."""

    kind: Literal["normal"]
    mean: Number
    std: NonNegative


Distribution = Annotated[Union[UniformDistribution, NormalDistribution], Field(discriminator="kind")]
DISTRIBUTION_KINDS = ("uniform", "normal")


class Uncertainty(Strict):
    """What differs from one Monte Carlo sample to the next (each key optional).

    physical: scale factors on the experiment's true plant by parameter name (1 = the plant as the
    experiment states it); the rest replace the experiment's value: the disturbance's amplitude
    (its value for a constant) [position unit/s^2] and a sine's omega [rad/s], the encoder's
    resolution [position unit], the delays [s] and the gyro's noise [position unit/s]. Position-like
    values are multiplied by position_scale, as everywhere in the file.
    """

    physical: dict[str, Distribution] = {}
    disturbance_amplitude: Distribution | None = None
    disturbance_omega: Distribution | None = None
    encoder_resolution: Distribution | None = None
    measurement_delay: Distribution | None = None
    actuation_delay: Distribution | None = None
    gyro_noise: Distribution | None = None


class TuneObjective(Strict):
    """The percentile over the samples of each sample's RMS tracking error in the window."""

    percentile: Annotated[float, Field(gt=0, le=100)] = 95.0
    window: str | None = None  # default: "after_startup" if windows.startup is given, else "whole"


class TuneConstraints(Strict):
    """Each optional; a number bounds the same percentile (over the samples) of that metric in the window.

    torque_variation: total variation of the commanded torque per second [torque unit/s] (chatter);
    observer_stable: the discrete ESO's error dynamics at the sample time have every eigenvalue
    inside the unit circle (with this margin: spectral radius <= 1 - margin).
    """

    saturated_fraction: Annotated[float, Field(ge=0, le=1)] | None = None
    rms_torque: NonNegative | None = None
    torque_variation: NonNegative | None = None
    observer_stable: bool = True
    observer_margin: Annotated[float, Field(ge=0, lt=1)] = 0.0


class Tune(Strict):
    """`kappa tune`: which tunables to search (bounds within the spec's), over which uncertainty.

    tunables: name -> [low, high]; the spec's tunables and the kappa law's innovation_limit.
    controller: the index (in the file's list) of the kappa controller to tune; default the first.
    """

    tunables: Annotated[dict[str, Annotated[list[Number], Field(min_length=2, max_length=2)]],
                        Field(min_length=1)]
    uncertainty: Uncertainty = Uncertainty()
    objective: TuneObjective = TuneObjective()
    constraints: TuneConstraints = TuneConstraints()
    samples: Annotated[int, Field(ge=1, le=100000)] = 64
    trials: Annotated[int, Field(ge=1, le=100000)] = 40
    seed: Seed = 0
    sampler: Literal["tpe", "random"] = "tpe"
    controller: Annotated[int, Field(ge=0)] | None = None


# ----------------------------------------------------------------------------- the experiment
class Windows(Strict):
    """Where metrics are scored besides the whole run: after a start-up time, and named windows."""

    startup: Seconds | None = None  # "after start-up" window: t >= startup
    named: dict[str, Annotated[list[Seconds], Field(min_length=2, max_length=2)]] = {}


class Seeds(Strict):
    gyro: Seed = 0
    disturbance: Seed = 0


class ExperimentFile(Strict):
    """One experiment: everything a run needs (see docs of each part)."""

    title: str = ""
    spec: str = "lever_arm"  # built-in name, or a path relative to the experiment file
    parameters: str | None = None  # parameter file of identified values (kappa.codegen.params_file)
    position_scale: Positive | Literal["range"] = 1.0
    sample_time: Positive | None = None  # default: the spec's sample_time
    duration: Annotated[float, Field(gt=0, le=600)]
    tunables: dict[str, Number] = {}
    windows: Windows = Windows()
    reference: Reference
    plant: Plant = Plant()
    sensors: Sensors = Sensors()
    seeds: Seeds = Seeds()
    controllers: Annotated[list[Controller], Field(min_length=1)]
    claims: str | None = None  # a claim set of sim.claims checked on the runs (the paper's files)
    plot: Literal["runs", "estimation"] = "runs"
    tune: Tune | None = None  # what `kappa tune` searches, and over which uncertainty
