"""Experiment files: read, override, validate and resolve an experiment against its spec.

An experiment is a TOML file (schema: `sim.experiment_schema`) that says everything a run needs:
the spec and an optional parameter file, sample time, duration and metric windows, the reference,
the true plant, the sensors, one or more controllers and the seeds. `load_experiment` turns a
file, a paper experiment's name (`fig12`) or a saved `--json` echo into a resolved `Experiment`:

1. the file is parsed (tomllib; JSON for .json), `--set key.path=value` overrides are applied;
2. the result is validated against the schema: a bad key, type or value is one line naming the
   key path and what it allows (`sim.experiment_errors`);
3. it is resolved against the spec: defaults that follow from the spec are filled in, every
   position-like value is multiplied by `position_scale`, uncertain parameters become scale
   factors, sweeps become one controller each, and every value the spec bounds (tunables,
   parameter names, the reference against the position, velocity and acceleration ranges,
   initial state) is checked, again naming the key path.

The resolved experiment is the same schema with nothing left to choose: `Experiment.echo()`
dumps it, and loading that dump gives the same experiment, so a run reproduces bit for bit.

Amplitudes. The paper's experiments are for a plant whose position range is +-pi rad. A position
value the file leaves out (a reference's amplitude, the sine disturbance's) is the paper's value
times S = (smaller side of the spec's position range) / pi: 1 rad on the lever arm, 0.0318 m on a
plant of +-0.1 m. `position_scale = "range"` multiplies every position value the file gives by the
same S (the paper files use it, so their encoder, gyro noise and disturbance scale with the plant);
a number multiplies by that number; the default 1 takes values as written, in the spec's units.

For `kappa identify` and `kappa tune`: `Experiment` is immutable; `experiment.replace(...)`
(pydantic's model_copy of the resolved config, re-checked) gives a variant, e.g. one sampled plant
of a Monte Carlo run (`with_plant(scale=..., set=...)`), and `uncertain_parameters` lists what
the spec declares uncertain. `sim.experiment_run.run_experiment` runs any of them.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from kappa.codegen import params_file
from kappa.codegen.errors import KappaError, SpecError
from kappa.codegen.spec import PlantSpec
from kappa.codegen.specs import BUILTIN_SPECS, load_spec
from kappa.sim import experiment_schema as schema
from kappa.sim.experiment_errors import ExperimentError, from_validation

#: Where the paper's experiments live (package data: sim/experiments/paper/*.toml).
PAPER_DIR = Path(__file__).resolve().parent / "experiments" / "paper"

#: The paper's position values, for a plant of +-pi rad (the lever arm); see the module docstring.
PAPER_HALF_RANGE = math.pi

#: Keys whose values are file paths: given with --set, they are relative to the working directory.
PATH_KEYS = ("spec", "parameters", "reference.file", "plant.disturbance.file")

#: Shorthand options of the command line, and the key they set on every controller.
SHORTHANDS = {"h": "prediction_time", "eps": "observer_eps"}


def paper_names() -> list[str]:
    """The shipped paper experiments, fig3 ... fig13, in figure order."""
    return sorted((p.stem for p in PAPER_DIR.glob("*.toml")), key=lambda n: (len(n), n))


# ----------------------------------------------------------------------------- reading and --set
def read_raw(source: str | Path) -> tuple[dict, Path, str]:
    """(raw data, directory relative paths are taken from, name) of a paper name or a file.

    A .json file may be an experiment echo or a whole `kappa sim --json` output (its "experiment").
    """
    text_source = str(source)
    if text_source in paper_names():
        path = PAPER_DIR / f"{text_source}.toml"
    else:
        path = Path(source)
        if not path.is_file():
            raise ExperimentError(f"no experiment {text_source!r}: not a paper experiment"
                                  f" ({', '.join(paper_names())}) nor a file")
    try:
        text = path.read_text()
    except OSError as exc:
        raise ExperimentError(f"experiment {path}: cannot read it ({exc.strerror or exc})") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
            if isinstance(data, dict) and "experiment" in data and "runs" in data:
                data = data["experiment"]
        else:
            data = tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise ExperimentError(f"experiment {path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'}:"
                              f" {exc}") from None
    if not isinstance(data, dict):
        raise ExperimentError(f"experiment {path}: expected a table at the top")
    return data, path.resolve().parent, path.stem


def parse_value(text: str) -> object:
    """A --set value as TOML reads it (0.1, true, "x", [1, 2], {kind = "none"}); else the bare text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_set(data: dict, assignment: str) -> None:
    """Apply one `key.path=value` in place; list entries by number (controllers.0.label)."""
    key, sep, text = assignment.partition("=")
    if not sep or not key.strip():
        raise ExperimentError(f"--set {assignment!r}: expected key.path=value")
    parts = key.strip().split(".")
    value = parse_value(text.strip())
    if key.strip() in PATH_KEYS and isinstance(value, str) and Path(value).exists():
        value = str(Path(value).resolve())  # given on the command line: relative to the working directory
    node: object = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ExperimentError(f"--set {key}: {'.'.join(parts[:depth]) or 'the list'} has {len(node)}"
                                      f" entries; allowed: an index 0..{len(node) - 1}")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise ExperimentError(f"--set {key}: {'.'.join(parts[:depth])} is a value, not a table ({where})")


def apply_shorthand(data: dict, name: str, value: float) -> None:
    """--h / --eps: that tunable for every controller (a sweep over it becomes this one value)."""
    tunable = SHORTHANDS[name]
    data.setdefault("tunables", {})[tunable] = value
    for controller in data.get("controllers", []) if isinstance(data.get("controllers"), list) else []:
        if isinstance(controller, dict):
            for table in ("tunables", "sweep"):
                if isinstance(controller.get(table), dict):
                    controller[table].pop(tunable, None)


# ----------------------------------------------------------------------------- the resolved experiment
@dataclass(frozen=True)
class Experiment:
    """A resolved experiment: the config (schema.ExperimentFile, nothing left open) and its spec.

    `spec` is the controller's spec: the spec file's, with the parameter file's values applied.
    """

    name: str
    config: schema.ExperimentFile
    spec: PlantSpec
    source: str = ""

    @property
    def title(self) -> str:
        return self.config.title

    @property
    def units(self) -> dict[str, str]:
        return dict(self.spec.units)

    def echo(self) -> dict:
        """The resolved experiment as JSON-able data; loading it gives this experiment again."""
        return self.config.model_dump(mode="json", exclude_none=True)

    def replace(self, **changes) -> "Experiment":
        """A variant with top-level config keys replaced, resolved and checked again."""
        data = self.echo()
        for key, value in changes.items():
            data[key] = value.model_dump(mode="json", exclude_none=True) if hasattr(value, "model_dump") else value
        return resolve(data, Path("/"), self.name, self.source, spec=self.spec)

    def with_plant(self, scale: dict[str, float] | None = None, set: dict[str, float] | None = None) -> "Experiment":
        """The same experiment against another true plant (the seam a Monte Carlo run samples)."""
        plant = self.config.plant.model_dump(mode="json", exclude_none=True)
        plant.update(scale=dict(scale or {}), set=dict(set or {}))
        return self.replace(plant=plant)

    @cached_property
    def uncertain_parameters(self) -> dict[str, float]:
        """{name: relative uncertainty} the spec declares (PhysicalParameter.uncertainty)."""
        return {p.name: float(p.uncertainty) for p in self.spec.physical if p.uncertainty}


def load_experiment(source: str | Path, sets: list[str] | tuple = (), spec: str | PlantSpec | None = None,
                    shorthands: dict[str, float] | None = None) -> Experiment:
    """Read, override (--spec, --set, shorthands), validate and resolve an experiment.

    spec: a built-in name or a path (relative to the working directory), or a PlantSpec built in
    Python (its echo then names the spec only by name: reload it with the same object).
    """
    data, base, name = read_raw(source)
    spec_object = None
    if isinstance(spec, PlantSpec):
        spec_object, spec = spec.validate(), None
        data["spec"] = spec_object.name
    if spec is not None:  # given on the command line: a path is relative to the working directory
        data["spec"] = str(Path(spec).resolve()) if spec not in BUILTIN_SPECS and Path(spec).is_file() else spec
    for key, value in (shorthands or {}).items():
        if value is not None:
            if key in SHORTHANDS:
                apply_shorthand(data, key, value)
            elif key == "ts":
                data["sample_time"] = value
            elif key == "duration":
                data["duration"] = value
            else:
                raise ExperimentError(f"unknown shorthand {key!r}; allowed: h, eps, ts, duration")
    for assignment in sets:
        apply_set(data, assignment)
    return resolve(data, base, name, source=str(source), spec=spec_object)


def resolve(data: dict, base: Path, name: str, source: str = "", spec: PlantSpec | None = None) -> Experiment:
    """Validate raw data against the schema and resolve it against its spec (see module docstring).

    spec: use this PlantSpec instead of loading the one `data` names.
    """
    try:
        config = schema.ExperimentFile.model_validate(data)
    except ValidationError as exc:
        raise from_validation(exc, schema.ExperimentFile) from None
    return _Resolver(config, base, spec).experiment(name, source)


def _given(model) -> dict:
    """The keys an override gives (not None), as model objects (not dumped to dicts)."""
    return {k: getattr(model, k) for k in type(model).model_fields if getattr(model, k) is not None}


def _fields(model) -> dict:
    return {k: getattr(model, k) for k in type(model).model_fields}


def _path(base: Path, text: str) -> Path:
    path = Path(text)
    return path if path.is_absolute() else (base / path)


def position_half_range(spec: PlantSpec) -> float:
    """The smaller distance from 0 to an end of the position range (its half-width if 0 is outside)."""
    rng = spec.ranges["position"]
    if rng.min < 0.0 < rng.max:
        return min(-rng.min, rng.max)
    return (rng.max - rng.min) / 2.0


def range_scale(spec: PlantSpec) -> float:
    """S of the module docstring: position units per paper rad (1.0 for a +-pi rad plant)."""
    return position_half_range(spec) / PAPER_HALF_RANGE


def read_columns(path: Path, columns: tuple[str, ...], where: str) -> list[np.ndarray]:
    """Named numeric columns of a CSV file with a header row."""
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ExperimentError(f"{where}: cannot read {path} ({exc.strerror or exc})") from None
    if not rows:
        raise ExperimentError(f"{where}: {path} is empty")
    header = [h.strip() for h in rows[0]]
    out = []
    for column in columns:
        if column not in header:
            raise ExperimentError(f"{where}: {path} has no column {column!r}; it has {', '.join(header)}")
        index = header.index(column)
        try:
            out.append(np.array([float(row[index]) for row in rows[1:] if row], dtype=float))
        except (ValueError, IndexError):
            raise ExperimentError(f"{where}: column {column!r} of {path} holds a value that is not a number") from None
    return out


class _Resolver:
    """Resolves one validated config against its spec; every error names its key path."""

    def __init__(self, config: schema.ExperimentFile, base: Path, spec: PlantSpec | None = None) -> None:
        self.raw = config
        self.base = base
        if spec is not None:  # built in Python, or reused by Experiment.replace
            self.spec_source = config.spec
        else:
            builtin = config.spec in BUILTIN_SPECS
            self.spec_source = config.spec if builtin else str(_path(base, config.spec).resolve())
            if not builtin and not Path(self.spec_source).is_file():
                raise ExperimentError(f"spec: {config.spec!r} is neither a built-in spec nor a file; allowed:"
                                      f" {', '.join(BUILTIN_SPECS)} or the path of a spec .py file")
            try:
                spec = load_spec(self.spec_source)
            except SpecError as exc:
                raise ExperimentError(f"spec: {exc}") from None
        self.parameters = None
        if config.parameters is not None:
            self.parameters = str(_path(base, config.parameters).resolve())
            try:
                spec = params_file.read(self.parameters).apply(spec, f"parameters ({self.parameters})")
            except KappaError as exc:
                raise ExperimentError(f"parameters: {exc}") from None
        self.spec = spec
        self.paper = range_scale(spec)
        self.scale = self.paper if config.position_scale == "range" else float(config.position_scale)

    # ------------------------------------------------------------------ helpers
    def given(self, value: float | None, paper_default: float) -> float:
        """A position value: as given times position_scale, or the paper's value scaled to the range."""
        return self.scale * value if value is not None else self.paper * paper_default

    def tunables(self, values: dict[str, float], where: str) -> dict[str, float]:
        names = [t.name for t in self.spec.tunables]
        for name, value in values.items():
            if name == "sample_time":
                raise ExperimentError(f"{where}.sample_time: set sample_time at the top level (one sample grid"
                                      " for every run)")
            if name not in names:
                raise ExperimentError(f"{where}.{name}: not a tunable of spec {self.spec.name!r}; allowed:"
                                      f" {', '.join(n for n in names if n != 'sample_time')}")
            t = self.spec.tunable(name)
            if t.kind == "int" and value != round(value):
                raise ExperimentError(f"{where}.{name}: {value:g} is not allowed; allowed: a whole number in"
                                      f" [{t.min:g}, {t.max:g}]")
            if not t.min <= value <= t.max:
                raise ExperimentError(f"{where}.{name}: {value:g} {t.unit} is not allowed; allowed:"
                                      f" [{t.min:g}, {t.max:g}] {t.unit} (the spec's range of {name})")
        return {k: float(v) for k, v in values.items()}

    def physical_names(self, names, where: str) -> None:
        known = [p.name for p in self.spec.physical]
        for name in names:
            if name not in known:
                raise ExperimentError(f"{where}.{name}: not a physical parameter of spec {self.spec.name!r};"
                                      f" allowed: {', '.join(known)}")

    # ------------------------------------------------------------------ parts
    def sample_time(self) -> float:
        t = self.spec.tunable("sample_time")
        value = self.raw.sample_time if self.raw.sample_time is not None else t.default
        if not t.min <= value <= t.max:
            raise ExperimentError(f"sample_time: {value:g} s is not allowed; allowed: [{t.min:g}, {t.max:g}] s"
                                  " (the spec's range of sample_time)")
        if value > self.raw.duration:
            raise ExperimentError(f"sample_time: {value:g} s is longer than the duration {self.raw.duration:g} s")
        return float(value)

    def reference(self, ref):
        g = self.given
        if isinstance(ref, schema.StepReference):
            return ref.model_copy(update={"amplitude": g(ref.amplitude, 1.0)})
        if isinstance(ref, schema.RampReference):
            return ref.model_copy(update={"amplitude": g(ref.amplitude, 1.0)})
        if isinstance(ref, schema.HarmonicReference):
            return ref.model_copy(update={"amplitude": g(ref.amplitude, 1.0), "offset": self.scale * ref.offset})
        if isinstance(ref, schema.MultiSineReference):
            n = len(ref.frequencies_hz)
            if ref.amplitudes is None:
                if n != 2:
                    raise ExperimentError(f"reference.amplitudes: missing; allowed: one amplitude per frequency"
                                          f" ({n} frequencies; the default 0.5, 0.25 is for two)")
                amplitudes = [self.paper * 0.5, self.paper * 0.25]
            else:
                amplitudes = [self.scale * a for a in ref.amplitudes]
            phases = list(ref.phases) if ref.phases is not None else [0.0] * n
            for key, values in (("amplitudes", amplitudes), ("phases", phases)):
                if len(values) != n:
                    raise ExperimentError(f"reference.{key}: {len(values)} values is not allowed; allowed: one per"
                                          f" frequency ({n})")
            return ref.model_copy(update={"amplitudes": amplitudes, "phases": phases})
        if isinstance(ref, schema.TimeVaryingReference):
            return ref.model_copy(update={"plateau": g(ref.plateau, 1.0),
                                          "chirp_amplitude": g(ref.chirp_amplitude, 0.3)})
        if isinstance(ref, schema.PointToPointReference):
            return ref.model_copy(update={"target": g(ref.target, 1.0),
                                          "start_position": self.scale * ref.start_position})
        if isinstance(ref, schema.CsvReference):
            return ref.model_copy(update={"file": str(_path(self.base, ref.file).resolve())})
        raise AssertionError(ref)  # pragma: no cover - the schema lists every kind

    def disturbance(self, d, where: str):
        if isinstance(d, schema.ConstantDisturbance):
            return d.model_copy(update={"value": self.scale * d.value})
        if isinstance(d, schema.SineDisturbance):
            return d.model_copy(update={"amplitude": self.given(d.amplitude, 0.3)})
        if isinstance(d, schema.StepDisturbance):
            return d.model_copy(update={"amplitude": self.scale * d.amplitude})
        if isinstance(d, schema.NoiseDisturbance):
            return d.model_copy(update={"std": self.scale * d.std})
        if isinstance(d, schema.CsvDisturbance):
            return d.model_copy(update={"file": str(_path(self.base, d.file).resolve())})
        return d

    def plant(self, p: schema.Plant, where: str) -> schema.Plant:
        self.physical_names(p.scale, f"{where}.scale")
        self.physical_names(p.set, f"{where}.set")
        both = sorted(set(p.scale) & set(p.set))
        if both:
            raise ExperimentError(f"{where}.set.{both[0]}: also in {where}.scale; allowed: one of the two")
        scale = {}
        if p.uncertain != "nominal":
            sign = 1.0 if p.uncertain == "upper" else -1.0
            scale = {q.name: 1.0 + sign * q.uncertainty for q in self.spec.physical
                     if q.uncertainty and q.name not in p.set}
            if not scale and not p.set:
                raise ExperimentError(f"{where}.uncertain: spec {self.spec.name!r} declares no uncertain physical"
                                      " parameter; allowed: 'nominal', or scale / set parameters by name")
        for name, factor in p.scale.items():
            scale[name] = scale.get(name, 1.0) * factor
        x0 = [self.scale * v for v in p.initial_state]
        for value, key in zip(x0, ("position", "velocity")):
            rng = self.spec.ranges[key]
            if not rng.contains(value):
                raise ExperimentError(f"{where}.initial_state: {key} {value:g} {rng.unit} is not allowed; allowed:"
                                      f" [{rng.min:g}, {rng.max:g}] {rng.unit} (the spec's {key} range)")
        return p.model_copy(update={"uncertain": "nominal", "scale": scale, "set": dict(p.set),
                                    "initial_state": x0,
                                    "disturbance": self.disturbance(p.disturbance, f"{where}.disturbance")})

    def sensors(self, s: schema.Sensors, where: str) -> schema.Sensors:
        encoder = s.encoder
        if isinstance(encoder, schema.QuantisedEncoder):
            if (encoder.resolution is None) == (encoder.counts_per_revolution is None):
                raise ExperimentError(f"{where}.encoder: give resolution or counts_per_revolution, one of them")
            if encoder.counts_per_revolution is not None:
                unit = self.spec.units["position"]
                if unit != "rad":
                    raise ExperimentError(f"{where}.encoder.counts_per_revolution: the spec's position is in {unit},"
                                          f" not rad; allowed: resolution [{unit}]")
                resolution = 2.0 * math.pi / encoder.counts_per_revolution
            else:
                resolution = self.scale * encoder.resolution
            encoder = schema.QuantisedEncoder(kind="quantised", resolution=resolution)
        gyro = s.gyro
        if isinstance(gyro, schema.RateGyro):
            gyro = gyro.model_copy(update={"noise": self.scale * gyro.noise, "bias": self.scale * gyro.bias})
        return s.model_copy(update={"encoder": encoder, "gyro": gyro})

    def windows(self, duration: float) -> schema.Windows:
        w = self.raw.windows
        if w.startup is not None and not w.startup < duration:
            raise ExperimentError(f"windows.startup: {w.startup:g} s is not allowed; allowed: < the duration"
                                  f" {duration:g} s")
        for name, (t0, t1) in w.named.items():
            if name in ("whole", "after_startup"):
                raise ExperimentError(f"windows.named.{name}: the name is taken; allowed: any other name")
            if not t0 < t1 <= duration:
                raise ExperimentError(f"windows.named.{name}: [{t0:g}, {t1:g}] s is not allowed; allowed: start <"
                                      f" end <= the duration {duration:g} s")
        return w

    def controllers(self, base_tunables: dict[str, float]) -> list:
        out = []
        for i, c in enumerate(self.raw.controllers):
            where = f"controllers[{i}]"
            own = self.tunables(c.tunables, f"{where}.tunables")
            for key, values in c.sweep.items():
                for value in values:
                    self.tunables({key: value}, f"{where}.sweep")
            for combo in itertools.product(*c.sweep.values()):
                tunables = {**self.spec.tunable_defaults(), **base_tunables, **own, **dict(zip(c.sweep, combo))}
                tunables.pop("sample_time", None)
                out.append(self.controller(c, tunables, where))
        labels = [c.label for c in out]
        for label in labels:
            if labels.count(label) > 1:
                raise ExperimentError(f"controllers: label {label!r} is used twice; allowed: a label per run"
                                      " (a sweep's label can use its value: \"h={prediction_time:g}\")")
        return out

    def controller(self, c, tunables: dict[str, float], where: str):
        from kappa.sim.baselines import matched_gain, pid_gains
        from kappa.sim.baselines.nmpc import INPUT_REGULARISATION

        try:
            label = (c.label or c.kind).format(**tunables)
        except (KeyError, ValueError, IndexError) as exc:
            raise ExperimentError(f"{where}.label: {c.label!r} cannot be formatted ({exc}); allowed: text with"
                                  " {tunable} fields, e.g. \"h={prediction_time:g}\"") from None
        update: dict = {"label": label, "tunables": tunables, "sweep": {}}
        if c.plant is not None:
            merged = self.raw.plant.model_copy(update=_given(c.plant))
            update["plant"] = schema.PlantOverride(**_fields(self.plant(merged, f"{where}.plant")))
        if c.sensors is not None:
            merged = self.raw.sensors.model_copy(update=_given(c.sensors))
            update["sensors"] = schema.SensorsOverride(**_fields(self.sensors(merged, f"{where}.sensors")))
        h = tunables["prediction_time"]
        if isinstance(c, schema.BacksteppingController):
            try:
                gain = matched_gain(h)
            except ValueError as exc:
                raise ExperimentError(f"{where}.c1: {exc}") from None
            update["c1"] = c.c1 if c.c1 is not None else gain
            update["c2"] = c.c2 if c.c2 is not None else gain
            for key in ("theta_bounds", "p_ratio_bounds"):
                lo, hi = getattr(c, key)
                if not lo <= 1.0 <= hi:
                    raise ExperimentError(f"{where}.{key}: [{lo:g}, {hi:g}] is not allowed; allowed: [low, high]"
                                          " around the nominal 1")
        elif isinstance(c, schema.PidController):
            designed = pid_gains(self.spec.b_nominal, h, c.integral_pole)
            for key, value in zip(("kp", "ki", "kd"), designed):
                update[key] = getattr(c, key) if getattr(c, key) is not None else value
        elif isinstance(c, schema.NmpcController):
            self.physical_names(c.model, f"{where}.model")
            if c.control_horizon > c.horizon:
                raise ExperimentError(f"{where}.control_horizon: {c.control_horizon} is not allowed; allowed: <="
                                      f" horizon ({c.horizon})")
            if c.input_weight is None:
                update["input_weight"] = tunables["control_weight"] + INPUT_REGULARISATION
        return c.model_copy(update=update)

    def distribution(self, d, where: str, scale: float = 1.0, positive: bool = False):
        """A distribution checked (low <= high; a factor must stay > 0) and multiplied by `scale`."""
        if isinstance(d, schema.UniformDistribution):
            if not d.low <= d.high:
                raise ExperimentError(f"{where}: low {d.low:g} > high {d.high:g}; allowed: low <= high")
            if positive and not d.low > 0.0:
                raise ExperimentError(f"{where}.low: {d.low:g} is not allowed; allowed: > 0 (a scale factor)")
            if not positive and d.low < 0.0 and where.split(".")[-1] != "disturbance_amplitude":
                raise ExperimentError(f"{where}.low: {d.low:g} is not allowed; allowed: >= 0")
            return d.model_copy(update={"low": scale * d.low, "high": scale * d.high})
        if positive and not d.mean > 4.0 * d.std:
            raise ExperimentError(f"{where}: mean {d.mean:g}, std {d.std:g} is not allowed; allowed: mean > 4 std"
                                  " (a scale factor must stay > 0)")
        return d.model_copy(update={"mean": scale * d.mean, "std": scale * d.std})

    def tune(self, t: schema.Tune | None, windows: schema.Windows, controllers: list):
        """The [tune] table resolved: bounds within the spec's, names checked, values scaled."""
        if t is None:
            return None
        from kappa.codegen.controller import ControllerOptions  # noqa: F401 - innovation_limit's meaning

        bounds = {}
        for name, (low, high) in t.tunables.items():
            where = f"tune.tunables.{name}"
            if name == "innovation_limit":
                if not 0.0 < low <= high:
                    raise ExperimentError(f"{where}: [{low:g}, {high:g}] is not allowed; allowed: 0 < low <= high"
                                          f" [{self.spec.units['position']}]")
                bounds[name] = [self.scale * low, self.scale * high]
                continue
            if name in ("sample_time", "reference_mode", "reference_amplitude", "reference_frequency"):
                raise ExperimentError(f"{where}: {name} is not tuned (it sets the run, not the law); allowed:"
                                      " prediction_time, observer_eps, control_weight, torque_limit,"
                                      " innovation_limit")
            self.tunables({name: low}, "tune.tunables")
            self.tunables({name: high}, "tune.tunables")
            if not low <= high:
                raise ExperimentError(f"{where}: low {low:g} > high {high:g}; allowed: [low, high]")
            bounds[name] = [float(low), float(high)]
        u = t.uncertainty
        self.physical_names(u.physical, "tune.uncertainty.physical")
        where = "tune.uncertainty"
        physical = {name: self.distribution(d, f"{where}.physical.{name}", positive=True)
                    for name, d in u.physical.items()}
        scaled = {"disturbance_amplitude": self.scale, "encoder_resolution": self.scale, "gyro_noise": self.scale,
                  "disturbance_omega": 1.0, "measurement_delay": 1.0, "actuation_delay": 1.0}
        others = {key: (self.distribution(getattr(u, key), f"{where}.{key}", factor)
                        if getattr(u, key) is not None else None) for key, factor in scaled.items()}
        disturbance = self.raw.plant.disturbance
        if u.disturbance_amplitude is not None and not isinstance(
                disturbance, (schema.ConstantDisturbance, schema.SineDisturbance, schema.StepDisturbance)):
            raise ExperimentError(f"{where}.disturbance_amplitude: the plant's disturbance is {disturbance.kind!r};"
                                  " allowed: with a constant, sine or step disturbance")
        if u.disturbance_omega is not None and not isinstance(disturbance, schema.SineDisturbance):
            raise ExperimentError(f"{where}.disturbance_omega: the plant's disturbance is {disturbance.kind!r};"
                                  " allowed: with a sine disturbance")
        if u.gyro_noise is not None and not isinstance(self.raw.sensors.gyro, schema.RateGyro):
            raise ExperimentError(f"{where}.gyro_noise: the experiment has no gyro; allowed: with"
                                  " sensors.gyro.kind = \"rate\"")
        names = ["whole"] + (["after_startup"] if windows.startup is not None else []) + list(windows.named)
        window = t.objective.window or ("after_startup" if windows.startup is not None else "whole")
        if window not in names:
            raise ExperimentError(f"tune.objective.window: {window!r} is not allowed; allowed: {', '.join(names)}")
        kappa = [i for i, c in enumerate(controllers) if isinstance(c, schema.KappaLaw)]
        index = t.controller if t.controller is not None else (kappa[0] if kappa else None)
        if index is None or index not in kappa:
            allowed = ", ".join(str(i) for i in kappa) or "none (the file has no kappa controller)"
            raise ExperimentError(f"tune.controller: {index if index is not None else 'missing'} is not allowed;"
                                  f" allowed: the index of a kappa controller ({allowed})")
        return t.model_copy(update={
            "tunables": bounds,
            "uncertainty": u.model_copy(update={"physical": physical, **others}),
            "objective": t.objective.model_copy(update={"window": window}),
            "controller": index,
        })

    # ------------------------------------------------------------------ all of it
    def experiment(self, name: str, source: str) -> Experiment:
        from kappa.sim.claims import CLAIM_SETS

        raw = self.raw
        sample_time = self.sample_time()
        windows = self.windows(raw.duration)
        base_tunables = self.tunables(raw.tunables, "tunables")
        if raw.claims is not None and raw.claims not in CLAIM_SETS:
            raise ExperimentError(f"claims: {raw.claims!r} is not allowed; allowed: {', '.join(CLAIM_SETS)}")
        config = raw.model_copy(update={
            "spec": self.spec_source,
            "parameters": self.parameters,
            "position_scale": 1.0,
            "sample_time": sample_time,
            "tunables": base_tunables,
            "windows": windows,
            "reference": self.reference(raw.reference),
            "plant": self.plant(raw.plant, "plant"),
            "sensors": self.sensors(raw.sensors, "sensors"),
            "controllers": self.controllers(base_tunables),
        })
        config = config.model_copy(update={"tune": self.tune(raw.tune, windows, config.controllers)})
        experiment = Experiment(name, config, self.spec, source)
        from kappa.sim.experiment_run import check_reference

        check_reference(experiment)
        return experiment
