"""The identification fit against a known truth, in simulation (no board): `kappa identify`'s
numbers without the emulator.

The truth is the issue's: the lever arm with its inertia 25 % higher and its gravity torque 30 %
lower than the spec's nominal ones (arm lengths set to give both, masses as weighed), 0.3 deg
encoder, the default sample time, telemetry every 5 periods. The identifier is not told any of it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.spec import PhysicalParameter
from kappa.codegen.specs import load_spec
from kappa.sim.identification import IdentificationError, Record, design_excitation, fit_parameters
from kappa.sim.identification.identifiability import quantity
from kappa.sim.identification.synthetic import closed_loop_record, closed_loop_trace
from kappa.sim.kappa_controller import KappaController
from kappa.sim.plant import PlantModel
from kappa.sim.references import PeriodicMultiSine
from kappa.sim.sensors import Encoder, SensorSuite
from kappa.sim.simulate import simulate

RESOLUTION = math.radians(0.3)
DURATION_S = 6.0          # one and a half periods of the designed excitation
MODEL_TOLERANCE = 0.02    # the issue's 2 % on f(x, v) and b over the declared ranges


def lever_truth(spec, inertia_factor=1.25, gravity_factor=0.7) -> dict[str, float]:
    """r1, r2 giving I_o = factor * nominal and m1 r1 - m2 r2 = factor * nominal, masses nominal
    (the positive root of the quadratic in r2)."""
    p = {q.name: q.value for q in spec.physical}
    m1, m2 = p["m1"], p["m2"]
    inertia = inertia_factor * (m1 * p["r1"] ** 2 + m2 * p["r2"] ** 2)
    moment = gravity_factor * (m1 * p["r1"] - m2 * p["r2"])
    # r1 = (moment + m2 r2) / m1  ->  (m2^2 / m1 + m2) r2^2 + 2 moment m2 / m1 r2 + moment^2 / m1 - inertia = 0
    roots = np.roots([m2**2 / m1 + m2, 2 * moment * m2 / m1, moment**2 / m1 - inertia])
    r2 = float(max(roots.real))
    return {"r1": (moment + m2 * r2) / m1, "r2": r2}


def model_error(spec_a, spec_b) -> tuple[float, float]:
    """(max |f_a - f_b| / max |f_b| over the declared position and velocity ranges, |b_a / b_b - 1|)."""
    pos, vel = spec_b.ranges["position"], spec_b.ranges["velocity"]
    x, v = np.meshgrid(np.linspace(pos.min, pos.max, 61), np.linspace(vel.min, vel.max, 41))
    fa, fb = PlantModel(spec_a).f_true((x, v)), PlantModel(spec_b).f_true((x, v))
    return float(np.max(np.abs(fa - fb)) / np.max(np.abs(fb))), abs(PlantModel(spec_a).b_true / PlantModel(spec_b).b_true - 1)


@pytest.fixture(scope="module")
def lever():
    spec = load_spec("lever_arm")
    truth = PlantModel(spec, physical_set=lever_truth(spec))
    record = closed_loop_record(spec, truth, DURATION_S, resolution_rad=RESOLUTION)
    return spec, truth, record


@pytest.fixture(scope="module")
def lever_all(lever):
    spec, truth, record = lever
    return fit_parameters(spec, record, estimate_delay=False)


def test_the_truth_is_the_issues(lever):
    spec, truth, _ = lever
    nominal = PlantModel(spec)
    assert 1 / truth.b_true == pytest.approx(1.25 / nominal.b_true, rel=1e-12)      # I_o 25 % higher
    assert truth.f_true((0.0, 0.0)) / truth.b_true == pytest.approx(0.7 * nominal.f_true((0.0, 0.0)) / nominal.b_true,
                                                                     rel=1e-12)   # gravity torque 30 % lower


def test_all_five_parameters_give_two_identified_combinations_with_the_truth_inside(lever, lever_all):
    spec, truth, _ = lever
    result = lever_all
    assert result.rank == 2
    assert result.unidentified() == ["m1", "m2", "r1", "r2", "g"]      # m1 and r1 enter only through I_o and G
    assert all(e.ci95 is None for e in result.estimates)
    assert [c.name for c in result.combinations] == ["b", "f(theta=0, omega=0)"]
    for c in result.combinations:
        true = c.evaluate(spec, truth.physical_values)
        print(f"{c.name}: {c.value:.5g} +- {c.ci95:.3g} (true {true:.5g}, nominal {c.nominal:.5g})")
        assert abs(c.value - true) <= c.ci95                   # the interval holds the truth
        assert c.ci95 <= 0.01 * abs(true)                      # and says something (under 1 %)
        assert abs(c.nominal - true) > 10 * c.ci95             # the nominal value is far outside it
    # the values written reproduce the combinations (the point of the identified set nearest nominal)
    assert quantity(spec, "b", None, result.values()) == pytest.approx(result.combinations[0].value, rel=1e-9)
    assert any("not identifiable one by one" in n for n in result.notes)


def test_the_identified_model_agrees_with_the_true_plant_within_2_percent(lever, lever_all):
    spec, truth, _ = lever
    f_err, b_err = model_error(lever_all.spec, spec.with_physical(truth.physical_values))
    f_nom, b_nom = model_error(spec, spec.with_physical(truth.physical_values))
    print(f"identified: f {100 * f_err:.3f} %, b {100 * b_err:.3f} %; nominal: f {100 * f_nom:.1f} %, b {100 * b_nom:.1f} %")
    assert f_err <= MODEL_TOLERANCE and b_err <= MODEL_TOLERANCE
    assert f_nom > 10 * MODEL_TOLERANCE and b_nom > 10 * MODEL_TOLERANCE       # the nominal model is far off


def test_the_held_out_segments_validate(lever_all):
    v = lever_all.validation
    assert v.segments >= 1 and v.duration_s >= 1.0
    assert v.fit_percent >= 95.0, v.fit_percent
    # the fit is MATLAB's NRMSE, recomputed here from the arrays
    assert v.fit_percent == pytest.approx(
        100 * (1 - np.linalg.norm(v.measured - v.simulated) / np.linalg.norm(v.measured - v.measured.mean())))
    # the residual is the encoder's quantisation noise (uniform, step / sqrt(12)) within 20 %
    assert lever_all.residual_std == pytest.approx(RESOLUTION / math.sqrt(12), rel=0.2)


def test_two_lengths_alone_are_each_identified_with_the_truth_inside(lever):
    spec, truth, record = lever
    result = fit_parameters(spec, record, ["r1", "r2"], estimate_delay=False)
    assert result.rank == 2 and result.unidentified() == []
    for e in result.estimates:
        true = truth.physical_values[e.name]
        print(f"{e.name}: {e.value:.6g} +- {e.ci95:.3g} m (true {true:.6g}, nominal {e.nominal:g})")
        assert abs(e.value - true) <= e.ci95 <= 0.01 * true


def test_the_fitted_delay_of_a_record_without_one_is_small(lever):
    """The board's input delay is fitted as a nuisance; the simulation has none: the fit finds
    less than a tenth of a period, and the combinations keep the truth inside their intervals."""
    spec, truth, record = lever
    result = fit_parameters(spec, record, ["r1", "r2"])
    assert 0.0 <= result.input_delay_s <= 0.1 * spec.tunable("sample_time").default
    for c in result.combinations:
        assert abs(c.value - c.evaluate(spec, truth.physical_values)) <= c.ci95


def test_viscous_and_coulomb_friction_within_10_percent():
    """The issue's second plant: the pendulum with viscous and tanh-smoothed Coulomb friction, the
    true viscous friction 40 % higher, the Coulomb torque 30 % lower and the bob 10 % heavier.
    Measured: c +7.5 %, F_c +1.8 %, each inside its interval. The information alone gave c
    +-5.9 %, too narrow for its error: the Coulomb term shows at the velocity reversals, where the
    encoder's quantisation errors are not independent; the delete-one-segment jackknife sees it."""
    spec = load_spec("damped_pendulum")
    truth = PlantModel(spec, {"m": 1.1, "c": 1.4, "F_c": 0.7})
    record = closed_loop_record(spec, truth, DURATION_S, resolution_rad=RESOLUTION)
    result = fit_parameters(spec, record, ["m", "l", "c", "F_c"], estimate_delay=False)
    assert result.rank == 4
    for e in result.estimates:
        true = truth.physical_values[e.name]
        print(f"{e.name}: {e.value:.5g} +- {e.ci95:.2g} (true {true:.5g}, {100 * (e.value / true - 1):+.2f} %)")
        assert abs(e.value / true - 1) <= 0.10
        assert abs(e.value - true) <= e.ci95


def test_the_excitation_fits_the_spec():
    for name in ("lever_arm", "damped_pendulum"):
        spec = load_spec(name)
        ex = design_excitation(spec)
        ref = ex.reference()
        t = np.linspace(0, 2 / ex.frequency_hz, 4001)
        r, rd, rdd = ref.evaluate(t)
        assert np.max(np.abs(r)) <= 0.3 * spec.ranges["position"].max + 1e-9
        assert np.max(np.abs(rd)) <= 0.25 * spec.ranges["velocity"].max + 1e-9
        # the nominal model's torque along it, recomputed from the spec: within 70 % of the limit
        model = PlantModel(spec)
        tau = (rdd - model.f_true((r, rd))) / model.b_true
        assert np.max(np.abs(tau)) <= 0.7 * ex.torque_limit + 1e-9
        assert ex.torque_limit == pytest.approx(0.6 * spec.tunable("torque_limit").default)
        assert ex.prediction_time == pytest.approx(1.5 * spec.tunable("prediction_time").default)
        assert ex.board_settings()["reference_mode"] == 2


def test_the_identified_parameters_track_better_on_the_mismatched_plant(lever, lever_all, tmp_path):
    """The issue's third item in simulation: the parameter file applied as the spec's nominal values
    (what experiments' parameters = FILE does), the law on the true plant, the paper's periodic
    path: the RMS tracking error is lower than with the nominal spec (both printed), for the
    default law (only b enters it) and the model-assisted one (f_nom too)."""
    from kappa.codegen import params_file

    spec, truth, _ = lever
    path = params_file.write(tmp_path / "lever.toml", params_file.ParameterFile(lever_all.values(), spec.name))
    identified = params_file.read(path).apply(spec)
    assert identified.hash != spec.hash
    reference = PeriodicMultiSine()
    for options in (None, ControllerOptions(model_assisted=True)):
        rms = {}
        for label, model_spec in (("nominal", spec), ("identified", identified)):
            tr = simulate(KappaController(model_spec, options=options), truth, reference, 10.0,
                          SensorSuite(Encoder(RESOLUTION)))
            rms[label] = float(np.sqrt(np.mean((tr.x1 - tr.r) ** 2)))
        print(f"RMS tracking error ({'model-assisted' if options else 'plain'} law): nominal spec"
              f" {rms['nominal']:.5f} rad, identified {rms['identified']:.5f} rad")
        # measured: plain 0.01117 -> 0.01100 (b alone enters the law), model-assisted 0.01654 -> 0.01398
        assert rms["identified"] < (0.99 if options is None else 0.9) * rms["nominal"]


# ----------------------------------------------------------------------------- bad data
def test_a_record_too_short_is_refused(lever):
    spec, truth, _ = lever
    record = closed_loop_record(spec, truth, 1.4, resolution_rad=RESOLUTION)
    with pytest.raises(IdentificationError, match="the record is too short: 1.40 s in 3 gap-free segment"):
        fit_parameters(spec, record)


def test_a_record_without_excitation_is_refused(lever):
    spec, _, _ = lever
    t = np.arange(600) * 0.01
    record = Record.from_samples(t, np.zeros_like(t), np.full_like(t, 0.2), substeps=5, torque_limit=0.588,
                                 resolution=RESOLUTION)
    with pytest.raises(IdentificationError, match="the record has no excitation"):
        fit_parameters(spec, record)


def test_a_record_saturated_most_of_the_time_is_refused(lever):
    """The law under a torque limit below the gravity torque: saturated throughout."""
    spec, truth, _ = lever
    ex = dataclasses.replace(design_excitation(spec), torque_limit=0.1)
    record = closed_loop_record(spec, truth, 3.0, ex, RESOLUTION)
    assert record.saturated_share() > 0.5
    with pytest.raises(IdentificationError, match=r"the record is saturated \d+ % of the time"):
        fit_parameters(spec, record)


def test_a_fit_that_does_not_converge_is_refused(lever):
    spec, _, record = lever
    with pytest.raises(IdentificationError, match="the fit did not converge: ipopt says Maximum_Iterations_Exceeded"):
        fit_parameters(spec, record, max_iter=1)


def test_a_singular_covariance_is_refused(lever):
    """A parameter the ODE does not contain: the record cannot determine it."""
    spec, _, record = lever
    extra = dataclasses.replace(spec, physical=spec.physical + (PhysicalParameter("k_unused", 1.0, "1"),)).validate()
    with pytest.raises(IdentificationError, match="the covariance is singular: the record determines none"):
        fit_parameters(extra, record, ["k_unused"])


def test_gaps_split_segments_and_are_never_bridged(lever):
    spec, _, record = lever
    keep = np.ones(len(record.t), dtype=bool)
    keep[100:103] = False                                 # three lost frames
    holed = Record.from_samples(record.t[keep], record.y[keep], record.u[keep], substeps=5)
    for seg in holed.segments(0.5):
        t = holed.t[seg.start:seg.start + len(seg.y)]
        assert np.allclose(np.diff(t), holed.dt)
