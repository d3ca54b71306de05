"""The paper's experiments as named scenarios: `run_scenario("fig12")` -> runs, metrics and claims.

A scenario is a list of runs (controller + plant + sensors + reference + disturbance) and a list
of claims from the paper checked on the measured numbers. Every kappa-law run is built through
`kappa_backend`, so the same scenario runs the Python reference, the generated C (SIL) or the
firmware on the emulated board (PIL) without changing a line here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.errors import ScenarioError
from kappa.codegen.spec import PlantSpec
from kappa.codegen.specs import load_spec
from kappa.sim import claims as claim_checks
from kappa.sim.baselines import AdaptiveBackstepping, ArduinoPID, ModelBasedLaw, NMPC
from kappa.sim.disturbances import NoDisturbance, Sinusoid
from kappa.sim.interfaces import SampledController
from kappa.sim.kappa_controller import KappaController
from kappa.sim.metrics import run_metrics
from kappa.sim.plant import PlantModel, arm_length_error
from kappa.sim.references import make_reference
from kappa.sim.sensors import Encoder, Gyro, SensorSuite
from kappa.sim.simulate import Trace, simulate

#: Builds the kappa law for a run: (spec, tunables, options, label) -> SampledController.
KappaBackend = Callable[..., SampledController]

#: Overrides a user may give on the command line, with what they set.
OVERRIDES = {
    "h": "prediction_time [s]",
    "eps": "observer_eps [s]",
    "ts": "sample_time [s]",
    "duration": "simulated time [s], 0 < duration <= 600",
}

UNCERTAINTY = 0.2  # +20 % arm lengths in figs 10-13 (the paper's "20 % error")
GYRO_NOISE_RAD_S = 0.01  # MPU6050-like rate noise at 50 Hz [rad/s], figs 10-13


@dataclass
class Run:
    """One closed-loop simulation of a scenario and its metrics."""

    label: str
    controller_kind: str  # "kappa", "model-law", "nmpc", "backstepping", "pid"
    trace: Trace
    metrics: dict[str, float]


@dataclass
class ScenarioResult:
    name: str
    title: str
    runs: list[Run]
    claims: list[claim_checks.Claim] = field(default_factory=list)
    settings: dict[str, float | str] = field(default_factory=dict)

    def run(self, label: str) -> Run:
        for r in self.runs:
            if r.label == label:
                return r
        raise KeyError(label)

    def to_json(self) -> dict:
        return {
            "scenario": self.name,
            "title": self.title,
            "settings": self.settings,
            "runs": [{"label": r.label, "controller": r.controller_kind, **_json_numbers(r.metrics)}
                     for r in self.runs],
            "claims": [c.to_json() for c in self.claims],
        }


def _json_numbers(metrics: dict) -> dict:
    """NaN (e.g. a settling time never reached) is not JSON: it becomes null."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in metrics.items()}


@dataclass
class _Context:
    """What every scenario builder gets: the spec, resolved settings and the kappa back end."""

    spec: PlantSpec
    settings: dict[str, float]
    backend: KappaBackend
    progress: bool

    def tunables(self, **extra: float) -> dict[str, float]:
        values = {
            "prediction_time": self.settings["h"],
            "observer_eps": self.settings["eps"],
            "sample_time": self.settings["ts"],
        }
        values.update(extra)
        return values

    @property
    def torque_limit(self) -> float:
        return self.spec.tunable("torque_limit").default

    def simulate(self, label, kind, controller, reference, plant=None, sensors=None, disturbance=None) -> Run:
        trace = simulate(
            controller,
            plant or PlantModel(self.spec),
            reference,
            self.settings["duration"],
            sensors or SensorSuite.exact(),
            disturbance=disturbance or NoDisturbance(),
            progress=self.progress,
            label=label,
        )
        return Run(label, kind, trace, run_metrics(trace, self.torque_limit))

    def kappa(self, label: str, options: ControllerOptions | None = None, **tunables: float) -> SampledController:
        return self.backend(self.spec, self.tunables(**tunables), options, label)

    def uncertain_plant(self) -> PlantModel:
        return PlantModel(self.spec, arm_length_error(self.spec, UNCERTAINTY))

    def hardware_sensors(self) -> SensorSuite:
        return SensorSuite(Encoder(math.radians(0.3)), Gyro(50.0, GYRO_NOISE_RAD_S, seed=1))

    def sweep(self, name: str, default: tuple[float, ...]) -> tuple[float, ...]:
        """The paper's values of a swept setting, or the single value the user overrode."""
        return (self.settings[name],) if name in self.settings.get("_overridden", ()) else default


#: The model-assisted ESO with the gyro: with the exact model the ESO estimates ~0 and the law is
#: the paper's exact-model law of figs 4-6, while still running through the generated step.
EXACT_MODEL = ControllerOptions(model_assisted=True, velocity_source="gyro")


# --------------------------------------------------------------------------- the scenarios
def _fig3(ctx: _Context) -> list[Run]:
    ref = make_reference("step", amplitude=1.0)
    return [
        ctx.simulate(f"h={h:g}", "model-law",
                     ModelBasedLaw(ctx.spec, ctx.tunables(prediction_time=h), mode="unconstrained"), ref)
        for h in ctx.sweep("h", (0.05, 0.2, 0.4))
    ]


def _fig4(ctx: _Context) -> list[Run]:
    ref = make_reference("step", amplitude=1.0)
    return [
        ctx.simulate(f"h={h:g}", "kappa", ctx.kappa(f"h={h:g}", EXACT_MODEL, prediction_time=h), ref)
        for h in ctx.sweep("h", (0.05, 0.2))
    ]


def _versus_nmpc(ctx: _Context, reference_name: str) -> list[Run]:
    ref = make_reference(reference_name)
    nmpc = NMPC(ctx.spec, ref, ctx.tunables(), sample_time=ctx.settings["ts"])
    return [
        ctx.simulate("kappa", "kappa", ctx.kappa("kappa", EXACT_MODEL), ref),
        ctx.simulate("nmpc", "nmpc", nmpc, ref),
    ]


def _fig5(ctx: _Context) -> list[Run]:
    return _versus_nmpc(ctx, "time_varying")


def _fig6(ctx: _Context) -> list[Run]:
    return _versus_nmpc(ctx, "harmonic")


def _fig10(ctx: _Context) -> list[Run]:
    ref = make_reference("periodic")
    return [
        ctx.simulate(f"eps={eps:g}", "kappa", ctx.kappa(f"eps={eps:g}", observer_eps=eps), ref,
                     ctx.uncertain_plant(), ctx.hardware_sensors(), Sinusoid())
        for eps in ctx.sweep("eps", (0.1, 0.02, 0.01))
    ]


def _fig12(ctx: _Context) -> list[Run]:
    ref = make_reference("time_varying")
    plant, dist = ctx.uncertain_plant(), Sinusoid()
    return [
        ctx.simulate("with ESO", "kappa", ctx.kappa("with ESO"), ref, plant, ctx.hardware_sensors(), dist),
        ctx.simulate("without ESO", "model-law",
                     ModelBasedLaw(ctx.spec, ctx.tunables(), mode="constrained", velocity="gyro"),
                     ref, plant, ctx.hardware_sensors(), dist),
        ctx.simulate("pid", "pid", ArduinoPID(ctx.spec, ctx.tunables()), ref, plant, ctx.hardware_sensors(), dist),
    ]


#: Conditions fig13 is also run under, to say where the paper's claim holds: (label suffix,
#: sensors factory name, with disturbance).
FIG13_CONDITIONS = (("exact sensors", "exact", True), ("no disturbance", "hardware", False))


def _fig13(ctx: _Context) -> list[Run]:
    ref = make_reference("periodic")
    plant = ctx.uncertain_plant()

    def pair(suffix: str, sensors: str, disturbed: bool) -> list[Run]:
        tag = f" ({suffix})" if suffix else ""
        dist = Sinusoid() if disturbed else NoDisturbance()
        make = ctx.hardware_sensors if sensors == "hardware" else SensorSuite.exact
        return [
            ctx.simulate("ESO law" + tag, "kappa", ctx.kappa("ESO law" + tag), ref, plant, make(), dist),
            ctx.simulate("backstepping" + tag, "backstepping",
                         AdaptiveBackstepping(ctx.spec, ctx.tunables(), velocity="gyro"), ref, plant, make(), dist),
        ]

    runs = pair("", "hardware", True)
    runs.append(ctx.simulate("pid", "pid", ArduinoPID(ctx.spec, ctx.tunables()), ref, plant,
                             ctx.hardware_sensors(), Sinusoid()))
    for condition in FIG13_CONDITIONS:
        runs += pair(*condition)
    return runs


@dataclass(frozen=True)
class Scenario:
    name: str
    title: str
    build: Callable[[_Context], list[Run]]
    check: Callable[[ScenarioResult, float], list[claim_checks.Claim]]
    defaults: dict[str, float]
    plot: str = "runs"  # "runs" or "estimation"


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("fig3", "Unconstrained law, step, h = 0.05 / 0.2 / 0.4", _fig3, claim_checks.fig3,
                 {"duration": 3.0}),
        Scenario("fig4", "Constrained law, step, h = 0.05 / 0.2, with kappa", _fig4, claim_checks.fig4,
                 {"duration": 3.0}),
        Scenario("fig5", "Time-varying path: closed-form law vs NMPC", _fig5, claim_checks.versus_nmpc,
                 {"duration": 10.0, "ts": 0.01}),
        Scenario("fig6", "Harmonic path: closed-form law vs NMPC", _fig6, claim_checks.versus_nmpc,
                 {"duration": 10.0, "ts": 0.01}),
        Scenario("fig10", "ESO law, eps = 0.1 / 0.02 / 0.01, 20 % arm error + disturbance", _fig10,
                 claim_checks.fig10, {"duration": 20.0}),
        Scenario("fig11", "ESO estimation errors for eps = 0.1 / 0.02 / 0.01", _fig10, claim_checks.fig11,
                 {"duration": 20.0}, plot="estimation"),
        Scenario("fig12", "With vs without ESO (and PID), time-varying path", _fig12, claim_checks.fig12,
                 {"duration": 20.0}),
        Scenario("fig13", "ESO law vs adaptive backstepping (and PID), periodic path", _fig13,
                 claim_checks.fig13, {"duration": 20.0}),
    )
}


def resolve_settings(spec: PlantSpec, scenario: Scenario, overrides: dict[str, float] | None) -> dict:
    """Scenario defaults, then spec defaults, then the user's overrides, each range-checked."""
    settings = {
        "h": spec.tunable("prediction_time").default,
        "eps": spec.tunable("observer_eps").default,
        "ts": spec.tunable("sample_time").default,
        **scenario.defaults,
    }
    overridden = []
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key not in OVERRIDES:
            raise ScenarioError(f"unknown override {key!r}; allowed: {', '.join(OVERRIDES)}")
        if key == "duration":
            if not 0.0 < float(value) <= 600.0:
                raise ScenarioError(f"duration {value:g} s: allowed 0 < duration <= 600")
        else:
            tunable = {"h": "prediction_time", "eps": "observer_eps", "ts": "sample_time"}[key]
            try:
                spec.tunable(tunable).check(value)
            except ValueError as exc:
                raise ScenarioError(f"--{key}: {exc}") from None
        settings[key] = float(value)
        overridden.append(key)
    settings["_overridden"] = tuple(overridden)
    return settings


def run_scenario(
    name: str,
    overrides: dict[str, float] | None = None,
    kappa_backend: KappaBackend | None = None,
    spec: PlantSpec | None = None,
    progress: bool = False,
) -> ScenarioResult:
    """Run scenario `name`; kappa runs use `kappa_backend` (default: the Python reference)."""
    if name not in SCENARIOS:
        raise ScenarioError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    scenario = SCENARIOS[name]
    spec = spec or load_spec()
    settings = resolve_settings(spec, scenario, overrides)
    ctx = _Context(spec, settings, kappa_backend or _python_backend, progress)
    runs = scenario.build(ctx)
    public = {k: v for k, v in settings.items() if not k.startswith("_")}
    result = ScenarioResult(name, scenario.title, runs, settings=public)
    result.claims = scenario.check(result, ctx.torque_limit)
    return result


def _python_backend(spec, tunables, options, label) -> SampledController:
    return KappaController(spec, tunables, options, label)
