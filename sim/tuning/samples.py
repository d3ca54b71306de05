"""The Monte Carlo set: one row per sample of everything the [tune] table makes uncertain.

Common random numbers: the set is drawn once from the seed, before any candidate is evaluated,
and every candidate runs against the same rows, so the difference between two candidates' scores
is the candidates' and not the draw's. Each quantity has its own stream (SeedSequence(seed)
spawned by position in QUANTITIES), so adding a quantity to the table does not change the draws
of the others, and a row depends only on (seed, its index), never on how rows are batched or on
which worker runs them. Each sample also gets its own gyro-noise seed from its own stream.

Normal draws of a quantity that cannot be negative (resolution, delays, noise) are clipped at
0; scale factors are refused by the resolver unless mean > 4 std, and clipped at 1e-6 of the mean.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kappa.sim import experiment_schema as schema
from kappa.sim.experiment import Experiment

#: The quantities besides the physical factors, in stream order (never reorder: it changes draws).
QUANTITIES = ("disturbance_amplitude", "disturbance_omega", "encoder_resolution", "measurement_delay",
              "actuation_delay", "gyro_noise", "gyro_seed")


def _draw(rng: np.random.Generator, d, n: int) -> np.ndarray:
    if isinstance(d, schema.UniformDistribution):
        return rng.uniform(d.low, d.high, n)
    return rng.normal(d.mean, d.std, n)


@dataclass(frozen=True)
class MonteCarloSet:
    """`size` samples: physical scale factors by name and the other quantities (absent: the experiment's)."""

    seed: int
    size: int
    physical: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, np.ndarray] = field(default_factory=dict)
    gyro_seed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def rows(self, indices) -> "MonteCarloSet":
        """The samples at `indices` (a batch), as a set of their own."""
        idx = np.asarray(indices, dtype=int)
        return MonteCarloSet(self.seed, len(idx), {k: v[idx] for k, v in self.physical.items()},
                             {k: v[idx] for k, v in self.values.items()}, self.gyro_seed[idx])

    def to_json(self) -> dict:
        return {"seed": self.seed, "size": self.size,
                "physical": {k: v.tolist() for k, v in self.physical.items()},
                "values": {k: v.tolist() for k, v in self.values.items()}, "gyro_seed": self.gyro_seed.tolist()}

    @classmethod
    def from_json(cls, data: dict) -> "MonteCarloSet":
        return cls(int(data["seed"]), int(data["size"]),
                   {k: np.asarray(v, dtype=float) for k, v in data["physical"].items()},
                   {k: np.asarray(v, dtype=float) for k, v in data["values"].items()},
                   np.asarray(data["gyro_seed"], dtype=np.int64))


def draw(uncertainty: schema.Uncertainty, size: int, seed: int) -> MonteCarloSet:
    """The set of `size` samples for `seed` (see the module docstring for the streams)."""
    names = sorted(uncertainty.physical)
    streams = np.random.SeedSequence(seed).spawn(len(QUANTITIES) + len(names))
    values = {}
    for key, stream in zip(QUANTITIES[:-1], streams):
        d = getattr(uncertainty, key)
        if d is not None:
            drawn = _draw(np.random.default_rng(stream), d, size)
            values[key] = drawn if key == "disturbance_amplitude" else np.maximum(drawn, 0.0)
    gyro_seed = np.random.default_rng(streams[len(QUANTITIES) - 1]).integers(0, 2**63 - 1, size, dtype=np.int64)
    physical = {}
    for name, stream in zip(names, streams[len(QUANTITIES):]):
        d = uncertainty.physical[name]
        floor = 1e-6 * (d.mean if isinstance(d, schema.NormalDistribution) else d.low)
        physical[name] = np.maximum(_draw(np.random.default_rng(stream), d, size), floor)
    return MonteCarloSet(seed, size, physical, values, gyro_seed)


def sample_experiment(experiment: Experiment, samples: MonteCarloSet, i: int, controller: int,
                      tunables: dict[str, float] | None = None, innovation_limit=None) -> Experiment:
    """Sample i as an ordinary experiment of the one controller: what `kappa sim` would run for it.

    The scalar twin of a batch row (tests compare the two); tunables and innovation_limit, when
    given, replace the controller's.
    """
    cfg = experiment.config
    c = cfg.controllers[controller]
    update: dict = {"label": c.label}
    if tunables:
        update["tunables"] = {**c.tunables, **tunables}
    if innovation_limit is not None:
        update["options"] = c.options.model_copy(update={"innovation_limit": innovation_limit})
    c = c.model_copy(update=update)
    plant_cfg = cfg.plant if c.plant is None else c.plant
    sensors_cfg = cfg.sensors if c.sensors is None else c.sensors
    scale = dict(plant_cfg.scale)
    sets = dict(plant_cfg.set)
    for name, factors in samples.physical.items():
        if name in sets:
            sets[name] = sets[name] * float(factors[i])
        else:
            scale[name] = scale.get(name, 1.0) * float(factors[i])
    v = {k: float(a[i]) for k, a in samples.values.items()}
    disturbance = plant_cfg.disturbance
    if "disturbance_amplitude" in v:
        key = "value" if isinstance(disturbance, schema.ConstantDisturbance) else "amplitude"
        disturbance = disturbance.model_copy(update={key: v["disturbance_amplitude"]})
    if "disturbance_omega" in v:
        disturbance = disturbance.model_copy(update={"omega_rad_s": v["disturbance_omega"]})
    plant = plant_cfg.model_copy(update={"scale": scale, "set": sets, "disturbance": disturbance,
                                         "actuation_delay": v.get("actuation_delay", plant_cfg.actuation_delay)})
    encoder = sensors_cfg.encoder
    if "encoder_resolution" in v:
        r = v["encoder_resolution"]
        encoder = schema.QuantisedEncoder(kind="quantised", resolution=r) if r > 0 else schema.PerfectEncoder(
            kind="perfect")
    gyro = sensors_cfg.gyro
    if "gyro_noise" in v and isinstance(gyro, schema.RateGyro):
        gyro = gyro.model_copy(update={"noise": v["gyro_noise"]})
    sensors = sensors_cfg.model_copy(update={
        "encoder": encoder, "gyro": gyro,
        "measurement_delay": v.get("measurement_delay", sensors_cfg.measurement_delay)})
    c = c.model_copy(update={"plant": None, "sensors": None})
    seeds = cfg.seeds.model_copy(update={"gyro": int(samples.gyro_seed[i])})
    return experiment.replace(plant=plant, sensors=sensors, seeds=seeds, tune=None,
                              controllers=[c.model_dump(mode="json", exclude_none=True)])
