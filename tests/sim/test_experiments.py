"""Experiment files: schema, resolution against a spec, the echo, the parts they build, windows.

Runs here are short (<= 1 s simulated); the paper-length runs are in test_paper_baseline.py and
tests/host/test_experiment_cli.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from support import REPO, SPECS
from kappa.codegen import params_file
from kappa.codegen.errors import SpecError
from kappa.codegen.specs import load_spec
from kappa.sim import plots
from kappa.sim.disturbances import BandLimitedNoise, Constant, SampledDisturbance
from kappa.sim.experiment import ExperimentError, load_experiment, paper_names, range_scale, resolve
from kappa.sim.experiment_run import plans, run_experiment
from kappa.sim.metrics import metric_key, window_metrics
from kappa.sim.plant import PlantModel
from kappa.sim.references import PointToPoint, Ramp, SampledReference

MSD = SPECS / "mass_spring_damper.py"
MSD_EXPERIMENT = SPECS / "mass_spring_damper.toml"


def minimal(**changes) -> dict:
    data = {"duration": 0.5, "reference": {"kind": "step", "amplitude": 0.5},
            "controllers": [{"kind": "kappa", "label": "k"}]}
    data.update(changes)
    return data


def resolved(data: dict, tmp_path=None):
    from pathlib import Path

    return resolve(data, Path(tmp_path or "."), "test")


# ----------------------------------------------------------------------------- the paper files
@pytest.mark.parametrize("spec", ["lever_arm", "damped_pendulum", str(MSD)])
@pytest.mark.parametrize("name", paper_names())
def test_every_paper_experiment_resolves_for_every_spec(name, spec):
    experiment = load_experiment(name, spec=spec)
    s = range_scale(experiment.spec)
    if name in ("fig10", "fig11", "fig12", "fig13"):
        declared = {p.name: 1.0 + p.uncertainty for p in experiment.spec.physical if p.uncertainty}
        assert experiment.config.plant.scale == declared and declared
        assert experiment.config.sensors.encoder.resolution == pytest.approx(math.radians(0.3) * s, rel=1e-15)
        assert experiment.config.plant.disturbance.amplitude == pytest.approx(0.3 * s, rel=1e-15)


def test_the_lever_arm_declares_its_arm_lengths_uncertain_by_20_percent():
    spec = load_spec()
    assert {p.name: p.uncertainty for p in spec.physical if p.uncertainty} == {"r1": 0.2, "r2": 0.2}
    assert load_experiment("fig12").config.plant.scale == {"r1": 1.2, "r2": 1.2}


def test_amplitudes_follow_the_spec_range():
    """S = smaller side of the position range / pi: 1 on the lever arm, 0.1/pi m on the linear plant."""
    assert range_scale(load_spec()) == 1.0
    msd = load_experiment("fig12", spec=str(MSD))
    s = 0.1 / math.pi
    assert range_scale(msd.spec) == pytest.approx(s, rel=1e-15)
    assert msd.config.reference.plateau == pytest.approx(s, rel=1e-15)
    assert msd.config.reference.chirp_amplitude == pytest.approx(0.3 * s, rel=1e-15)
    fig3 = load_experiment("fig3", spec=str(MSD))
    assert fig3.config.reference.amplitude == pytest.approx(s, rel=1e-15)


def test_a_sweep_becomes_one_controller_per_value_with_its_label():
    e = load_experiment("fig10")
    assert [c.label for c in e.config.controllers] == ["eps=0.1", "eps=0.02", "eps=0.01"]
    assert [c.tunables["observer_eps"] for c in e.config.controllers] == [0.1, 0.02, 0.01]
    collapsed = load_experiment("fig10", shorthands={"eps": 0.03})
    assert [c.label for c in collapsed.config.controllers] == ["eps=0.03"]


def test_a_controller_override_changes_only_its_run():
    e = load_experiment("fig13")
    runs = {p.label: p for p in plans(e)}
    assert runs["ESO law (exact sensors)"].sensors.encoder.kind == "perfect"
    assert runs["ESO law"].sensors.encoder.kind == "quantised"
    assert runs["ESO law (no disturbance)"].plant.disturbance.kind == "none"
    assert runs["ESO law (no disturbance)"].plant.scale == {"r1": 1.2, "r2": 1.2}
    assert runs["ESO law"].plant.disturbance.kind == "sine"


def test_the_echo_resolves_to_the_same_experiment(tmp_path):
    for name in paper_names():
        e = load_experiment(name, spec=str(MSD))
        echo = e.echo()
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(echo))
        again = load_experiment(path)
        assert again.config == e.config and again.echo() == echo
        assert again.spec.hash == e.spec.hash


def test_set_changes_any_key_and_values_parse_as_toml(tmp_path):
    e = load_experiment("fig12", ["duration=1.5", "controllers.0.tunables.observer_eps=0.03",
                                  "plant.disturbance={kind = \"none\"}", "controllers.2.label=PID"])
    assert e.config.duration == 1.5
    assert e.config.controllers[0].tunables["observer_eps"] == 0.03
    assert e.config.plant.disturbance.kind == "none"
    assert e.config.controllers[2].label == "PID"
    with pytest.raises(ExperimentError, match=r"--set controllers.7.label: controllers has 3 entries"):
        load_experiment("fig12", ["controllers.7.label=x"])
    with pytest.raises(ExperimentError, match="expected key.path=value"):
        load_experiment("fig12", ["duration"])


# ----------------------------------------------------------------------------- bad input: one line each
@pytest.mark.parametrize("data, message", [
    (minimal(durtion=1.0), "durtion: unknown key; allowed: title, spec, parameters"),
    (minimal(duration="long"), "duration: 'long' is not allowed; allowed: a number > 0 and <= 600"),
    (minimal(duration=700.0), "duration: 700.0 is not allowed; allowed: a number > 0 and <= 600"),
    (minimal(reference={"kind": "step", "amplitude": 5.0}), "reference: step 5 rad at t = 0 s: position spans"),
    (minimal(reference={"kind": "harmonic", "amplitude": 1.0, "frequency_hz": 5.0}),
     "reference: harmonic 1 rad at 5 Hz: velocity spans"),
    (minimal(controllers=[{"kind": "lqr"}]), "controllers[0].kind: unknown kind 'lqr'; allowed: 'kappa'"),
    (minimal(spec="no_such_plant"), "spec: 'no_such_plant' is neither a built-in spec nor a file; allowed: lever_arm"),
    (minimal(tunables={"prediction_time": 3.0}), "tunables.prediction_time: 3 s is not allowed; allowed: [0.02, 1] s"),
    (minimal(tunables={"gain": 3.0}), "tunables.gain: not a tunable of spec 'lever_arm'; allowed: prediction_time"),
    (minimal(plant={"scale": {"r3": 1.1}}), "plant.scale.r3: not a physical parameter of spec 'lever_arm'"),
    (minimal(controllers=[{"kind": "kappa", "options": {"discretisation": "tustin"}}]),
     "controllers[0].options.discretisation: 'tustin' is not allowed; allowed: one of 'current', 'zoh', 'euler'"),
    (minimal(windows={"startup": 0.7}), "windows.startup: 0.7 s is not allowed; allowed: < the duration 0.5 s"),
    (minimal(plant={"initial_state": [4.0, 0.0]}), "plant.initial_state: position 4 rad is not allowed"),
    (minimal(controllers=[{"kind": "kappa", "tunables": {"sample_time": 0.001}}]),
     "controllers[0].tunables.sample_time: set sample_time at the top level"),
    (minimal(controllers=[{"kind": "kappa", "label": "a"}, {"kind": "pid", "label": "a"}]),
     "controllers: label 'a' is used twice"),
    (minimal(controllers=[{"kind": "backstepping", "theta_bounds": [1.5, 4.0]}]),
     "controllers[0].theta_bounds: [1.5, 4] is not allowed; allowed: [low, high] around the nominal 1"),
    (minimal(controllers=[{"kind": "nmpc", "horizon": 4, "control_horizon": 6}]),
     "controllers[0].control_horizon: 6 is not allowed; allowed: <= horizon (4)"),
    (minimal(windows={"named": {"whole": [0.0, 0.4]}}), "windows.named.whole: the name is taken"),
])
def test_bad_input_names_the_key_path_and_what_is_allowed(data, message):
    with pytest.raises(ExperimentError) as info:
        resolved(data)
    text = str(info.value)
    assert message in text and "\n" not in text


def test_counts_per_revolution_needs_a_rotary_position():
    data = minimal(spec=str(MSD), reference={"kind": "step", "amplitude": 0.01},
                   sensors={"encoder": {"kind": "quantised", "counts_per_revolution": 1200}})
    with pytest.raises(ExperimentError, match=r"sensors.encoder.counts_per_revolution: the spec's position is in m,"
                                              r" not rad; allowed: resolution \[m\]"):
        resolved(data)
    rotary = resolved(minimal(sensors={"encoder": {"kind": "quantised", "counts_per_revolution": 1200}}))
    assert rotary.config.sensors.encoder.resolution == 2 * math.pi / 1200


# ----------------------------------------------------------------------------- spec values and parameter files
def test_with_physical_returns_a_new_spec_whose_hash_reflects_the_values():
    spec = load_spec()
    moved = spec.with_physical({"r1": 0.15})
    assert moved.physical_value("r1") == 0.15 and spec.physical_value("r1") == 0.14
    assert moved.hash != spec.hash and spec.with_physical({"r1": 0.14}).hash == spec.hash
    inertia = 0.5 * 0.15**2 + 0.6 * 0.15**2
    assert moved.b_nominal == pytest.approx(1.0 / inertia, rel=1e-15)
    with pytest.raises(SpecError, match="has no physical parameter 'r9'; it has m1, m2, r1, r2, g"):
        spec.with_physical({"r9": 1.0})
    with pytest.raises(SpecError, match="not a finite number"):
        spec.with_physical({"r1": float("nan")})


def test_uncertainty_is_not_part_of_the_hash():
    """The committed firmware's hash is unchanged: uncertainty describes tests, not the controller."""
    spec = load_spec()
    plain = spec.with_physical({})
    committed = json.loads((REPO / "firmware" / "generated" / "kappa_manifest.json").read_text())["spec"]["hash"]
    assert plain.hash == spec.hash == committed


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_parameter_file_round_trip_and_use_in_an_experiment(tmp_path, suffix):
    content = params_file.ParameterFile({"r1": 0.143, "m2": 0.61}, spec="lever_arm", source="test", units={"r1": "m"})
    path = params_file.write(tmp_path / f"identified{suffix}", content)
    assert params_file.read(path) == content
    e = resolved(minimal(parameters=path.name), tmp_path)
    assert e.spec.physical_value("r1") == 0.143 and e.spec.physical_value("m2") == 0.61
    assert e.spec.hash == load_spec().with_physical({"r1": 0.143, "m2": 0.61}).hash
    assert e.echo()["parameters"] == str(path)


def test_parameter_file_errors_name_the_problem(tmp_path):
    bad = tmp_path / "p.toml"
    bad.write_text('format = "kappa-parameters-1"\n[values]\nr7 = 1.0\n')
    with pytest.raises(ExperimentError, match="parameters: .*'r7' is not a physical parameter of spec 'lever_arm'"):
        resolved(minimal(parameters=str(bad)))
    bad.write_text('format = "kappa-parameters-1"\n[values]\nr1 = "long"\n')
    with pytest.raises(params_file.ParameterFileError, match=r"values.r1 = 'long'; allowed: a finite number"):
        params_file.read(bad)
    bad.write_text('[values]\nr1 = 1.0\n')
    with pytest.raises(params_file.ParameterFileError, match="format must be 'kappa-parameters-1'"):
        params_file.read(bad)


# ----------------------------------------------------------------------------- the parts
def test_ramp_and_point_to_point_derivatives():
    t = np.linspace(0.0, 2.0, 2001)
    r, rd, rdd = Ramp(0.4, 0.5, 0.8).evaluate(t)
    on = (t > 0.5 + 1e-9) & (t < 1.3 - 1e-9)
    np.testing.assert_allclose(rd[on], 0.5, rtol=1e-12)
    np.testing.assert_allclose(r[t >= 1.3], 0.4, rtol=1e-12)
    r, rd, rdd = PointToPoint(0.05, 0.01, 0.2, 0.5).evaluate(t)
    assert r[0] == 0.01 and r[-1] == pytest.approx(0.05, abs=1e-15)
    assert np.max(np.abs(rd)) == pytest.approx(1.875 * 0.04 / 0.5, rel=1e-6)  # at mid-move
    np.testing.assert_allclose(np.gradient(r, t)[1:-1], rd[1:-1], atol=2e-4)  # AD against differences


def test_sampled_reference_derivatives_come_from_the_smoothing_spline():
    """Samples of 0.3 sin(2 pi 0.5 t) every 10 ms: the spline's r' and r'' match the analytic
    ones to 0.1 % and 2 % of their amplitude away from the ends (a spline's ends are natural)."""
    t = np.arange(0.0, 4.0 + 1e-9, 0.01)
    w = 2 * np.pi * 0.5
    ref = SampledReference(t, 0.3 * np.sin(w * t), smoothing=1e-9)
    inner = np.linspace(0.5, 3.5, 301)
    r, rd, rdd = ref.evaluate(inner)
    np.testing.assert_allclose(r, 0.3 * np.sin(w * inner), atol=1e-5)
    np.testing.assert_allclose(rd, 0.3 * w * np.cos(w * inner), atol=1e-3 * 0.3 * w)
    np.testing.assert_allclose(rdd, -0.3 * w**2 * np.sin(w * inner), atol=2e-2 * 0.3 * w**2)
    with pytest.raises(ValueError, match="outside the samples"):
        ref.evaluate(np.array([5.0]))


def test_csv_reference_in_an_experiment(tmp_path):
    t = np.arange(0.0, 1.01, 0.01)
    (tmp_path / "path.csv").write_text("t,r\n" + "\n".join(f"{float(a)!r},{float(0.2 * np.sin(a))!r}" for a in t))
    e = resolved(minimal(duration=1.0, reference={"kind": "csv", "file": "path.csv"}), tmp_path)
    result = run_experiment(e)
    np.testing.assert_allclose(result.runs[0].trace.r, 0.2 * np.sin(result.runs[0].trace.t), atol=1e-4)
    with pytest.raises(ExperimentError, match=r"reference.file: the samples cover \[0, 1\] s; allowed: samples"
                                              r" covering the run, \[0, 2\] s"):
        resolved(minimal(duration=2.0, reference={"kind": "csv", "file": "path.csv"}), tmp_path)


def test_band_limited_noise_has_the_stated_rms_and_band():
    noise = BandLimitedNoise(std=0.5, bandwidth_hz=5.0, seed=3, components=50)
    period = 50 / 5.0  # the multisine repeats every n / bandwidth seconds
    t = np.arange(0.0, period, 1e-3)
    d = noise.evaluate(t)
    assert float(np.sqrt(np.mean(d**2))) == pytest.approx(0.5, rel=1e-3)
    spectrum = np.abs(np.fft.rfft(d)) / len(t)
    freqs = np.fft.rfftfreq(len(t), 1e-3)
    assert spectrum[freqs > 5.0 + 0.2].max() < 1e-9 * spectrum.max()  # nothing above the band
    np.testing.assert_array_equal(d, BandLimitedNoise(0.5, 5.0, seed=3, components=50).evaluate(t))
    assert not np.array_equal(d, BandLimitedNoise(0.5, 5.0, seed=4, components=50).evaluate(t))


def test_a_sampled_disturbance_integrates_as_the_same_constant():
    """A CSV disturbance of constant value is the Constant disturbance, step for step (MX vs SX)."""
    plant = PlantModel(load_spec())
    table = SampledDisturbance([0.0, 1.0, 2.0], [0.7, 0.7, 0.7])
    a = plant.stepper(table, 0.002)
    b = plant.stepper(Constant(0.7), 0.002)
    x = [0.1, 0.0]
    for k in range(50):
        xa, xb = a(*x, 0.2, k * 0.002), b(*x, 0.2, k * 0.002)
        np.testing.assert_allclose(xa, xb, rtol=1e-14, atol=1e-15)
        x = xa


def test_window_metrics_against_numpy():
    e = load_experiment(str(MSD_EXPERIMENT))
    result = run_experiment(e)
    run = result.run("kappa")
    tr = run.trace
    for name, (t0, t1) in {"whole": (0.0, 3.0), "after_startup": (1.0, 3.0), "loaded": (1.5, 3.0)}.items():
        keep = (tr.t >= t0 - 1e-12) & (tr.t <= t1 + 1e-12)
        w = run.windows[name]
        assert w["samples"] == int(keep.sum())
        assert w["rms_error_m"] == pytest.approx(float(np.sqrt(np.mean((tr.x1 - tr.r)[keep] ** 2))), rel=1e-13)
        assert w["peak_torque_n"] == float(np.max(np.abs(tr.u[keep])))
    assert run.windows["whole"]["rms_error_m"] == run.metrics["rms_error_m"]
    assert window_metrics(tr, 5.0, 9.0, 10.0)["samples"] == 0


def test_metric_keys_and_plot_axes_carry_the_spec_units():
    units = {"position": "m", "velocity": "m/s", "torque": "N"}
    assert metric_key("rms_error", units) == "rms_error_m" and metric_key("peak_torque", units) == "peak_torque_n"
    assert metric_key("iae", units) == "iae_m_s" and metric_key("rms_error") == "rms_error_rad"
    result = run_experiment(load_experiment(str(MSD_EXPERIMENT), ["duration=0.5", "windows.named={}",
                                                                   "windows.startup=0.2"]))
    assert "rms_error_m" in result.runs[0].metrics and "rms_error_rad" not in result.runs[0].metrics
    fig = plots.figure_runs([r.trace for r in result.runs], 5.0, units=result.units)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[:3] == ["position [m]", "error x1 - r [m]", "input [N]"]
    est = plots.figure_estimation([result.runs[0].trace], units=result.units)
    assert [ax.get_ylabel() for ax in est.axes] == ["x1 - xh1 [m]", "x2 - xh2 [m/s]", "eta - xh3 [m/s^2]"]


def test_an_experiment_built_in_python_and_sampled_over_its_uncertain_parameters():
    """The seam kappa tune will use: build from data, sample the declared bands, run each variant."""
    e = resolved(minimal(spec=str(MSD), duration=0.2, reference={"kind": "step", "amplitude": 0.02},
                         sensors={"encoder": {"kind": "perfect"}, "gyro": {"kind": "none"}}))
    assert e.uncertain_parameters == {"m": 0.1, "c": 0.3, "k": 0.2}
    rng = np.random.default_rng(7)
    seen = []
    for _ in range(3):
        scale = {name: float(1.0 + rng.uniform(-u, u)) for name, u in e.uncertain_parameters.items()}
        variant = e.with_plant(scale=scale)
        assert variant.config.plant.scale == scale and variant.echo()["spec"] == e.echo()["spec"]
        (plan,) = plans(variant)
        from kappa.sim.experiment_run import build_plant

        values = build_plant(variant, plan.plant).physical_values
        assert values == {p.name: p.value * scale[p.name] for p in e.spec.physical}
        seen.append(run_experiment(variant).runs[0].metric("rms_error"))
    assert len(set(seen)) == 3  # three plants, three different runs
    with pytest.raises(ExperimentError, match=r"plant.scale.q: not a physical parameter"):
        e.with_plant(scale={"q": 1.1})


def test_the_generated_c_is_named_by_implementation_and_sim_alone_says_it_needs_the_host():
    e = resolved(minimal(controllers=[{"kind": "kappa", "label": "c", "implementation": "float_c"}]))
    with pytest.raises(ExperimentError, match=r"controllers\[0\].implementation: 'float_c' needs the generated C"):
        run_experiment(e)
