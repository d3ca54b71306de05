"""Tests of the simulation core: references, plant integration, sensors, runner, metrics, plots."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.errors import SpecError
from kappa.codegen.specs import load_spec
from kappa.sim.disturbances import NoDisturbance, Sinusoid
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample
from kappa.sim.kappa_controller import KappaController
from kappa.sim.metrics import fit_error_dynamics, run_metrics, settling_time
from kappa.sim.plant import PlantModel, arm_length_error, default_substeps
from kappa.sim.plots import plot_estimation, plot_runs
from kappa.sim.references import Harmonic, PeriodicMultiSine, Step, TimeVarying, make_reference
from kappa.sim.sensors import Encoder, Gyro, SensorSuite
from kappa.sim.simulate import simulate

SPEC = load_spec()
TORQUE_LIMIT = SPEC.tunable("torque_limit").default


# --------------------------------------------------------------------------- references
SMOOTH_REFERENCES = [
    Harmonic(1.0, 0.5, offset=0.1, phase=0.3),
    PeriodicMultiSine(),
    TimeVarying(),
]


@pytest.mark.parametrize("reference", SMOOTH_REFERENCES, ids=lambda r: r.name)
def test_reference_derivatives_match_central_differences(reference):
    # Central difference of g: truncation h^2/6 max|g'''| + rounding ~ 2e-16 max|g| / h. Here
    # g = r and g = r': all references have |r'''|, |r''''| <= pi^4 < 100 (rad/s^3, rad/s^4)
    # and |r|, |r'| <= pi, so with h = 1e-4 s the bound is 1.7e-7 + 7e-12; we allow 3e-7.
    h = 1e-4
    t = np.linspace(0.05, 30.0, 997)
    r, rd, rdd = reference.evaluate(t)
    r_plus, rd_plus, _ = reference.evaluate(t + h)
    r_minus, rd_minus, _ = reference.evaluate(t - h)
    np.testing.assert_allclose((r_plus - r_minus) / (2 * h), rd, rtol=0, atol=3e-7)
    np.testing.assert_allclose((rd_plus - rd_minus) / (2 * h), rdd, rtol=0, atol=3e-7)
    # the second difference of r itself: h2^2/12 max|r''''| + 4 eps |r| / h2^2 with h2 = 1e-3
    h2 = 1e-3
    second = (reference.evaluate(t + h2)[0] - 2 * r + reference.evaluate(t - h2)[0]) / h2**2
    np.testing.assert_allclose(second, rdd, rtol=0, atol=1e-5)


def test_sample_agrees_with_evaluate():
    reference = TimeVarying()
    r, rd, rdd = reference.evaluate(np.array([0.0, 1.7, 12.3]))
    for i, ti in enumerate((0.0, 1.7, 12.3)):
        s = reference.sample(ti)
        assert isinstance(s, ReferenceSample)
        assert (s.r, s.rd, s.rdd) == pytest.approx((r[i], rd[i], rdd[i]), abs=1e-15)


def test_step_has_zero_derivatives_and_switches_at_t0():
    step = Step(amplitude=0.7, t0=0.5)
    r, rd, rdd = step.evaluate(np.array([0.0, 0.499, 0.5, 3.0]))
    np.testing.assert_array_equal(r, [0.0, 0.0, 0.7, 0.7])
    np.testing.assert_array_equal(rd, 0.0)
    np.testing.assert_array_equal(rdd, 0.0)


def test_time_varying_starts_at_rest_and_stays_in_spec_ranges():
    reference = TimeVarying()
    assert reference.sample(0.0) == ReferenceSample(0.0, 0.0, 0.0)
    reference.check_ranges(SPEC, duration_s=200.0)  # |r| < pi, |r''| < 100 rad/s^2
    r, _, rdd = reference.evaluate(np.arange(0.0, 200.0, 1e-3))
    assert np.max(np.abs(r)) < math.pi and np.max(np.abs(rdd)) < 100.0
    t = np.arange(0.0, 40.0, 0.01)  # not periodic: no shift by a whole period repeats it
    assert np.max(np.abs(reference.evaluate(t)[0] - reference.evaluate(t + 10.0)[0])) > 0.1


def test_periodic_default_is_periodic_and_bounded():
    reference = PeriodicMultiSine()
    t = np.linspace(0.0, 10.0, 1001)
    np.testing.assert_allclose(reference.evaluate(t)[0], reference.evaluate(t + 10.0)[0], atol=1e-12)
    assert np.max(np.abs(reference.evaluate(t)[0])) <= 0.75 + 1e-12


def test_make_reference_by_name():
    assert isinstance(make_reference("step", amplitude=2.0), Step)
    assert isinstance(make_reference("harmonic", amplitude=0.5, frequency_hz=0.3), Harmonic)
    assert isinstance(make_reference("periodic"), PeriodicMultiSine)
    assert isinstance(make_reference("time_varying"), TimeVarying)
    with pytest.raises(ValueError, match="unknown reference"):
        make_reference("square")
    assert "0.5 Hz" in Harmonic(1.0, 0.5).describe()


# --------------------------------------------------------------------------- plant
def _lever_arm_rhs(params: dict[str, float], u: float, disturbance):
    """The lever arm of eq. 46-51 written out in numpy, independent of the spec's SX."""
    m1, m2, r1, r2, g = (params[k] for k in ("m1", "m2", "r1", "r2", "g"))
    inertia = m1 * r1**2 + m2 * r2**2
    gravity = (m1 * g * r1 - m2 * g * r2)

    def rhs(t, x):
        return [x[1], (u - gravity * math.cos(x[0])) / inertia + disturbance.evaluate(t)]

    return rhs


def test_one_period_matches_solve_ivp_with_disturbance_and_wrong_arms():
    plant = PlantModel(SPEC, arm_length_error(SPEC, 0.2))
    assert plant.physical_values["r1"] == pytest.approx(0.14 * 1.2)
    disturbance = Sinusoid(amplitude=5.0, omega_rad_s=7.0)  # large and fast, so it matters
    ts = 0.01
    period = plant.one_period(disturbance, ts)
    assert plant.one_period(Sinusoid(5.0, 7.0), ts) is period  # cached per (d, Ts, substeps)
    x_rk4 = np.array([0.3, -0.5])
    x_ref = x_rk4.copy()
    for k in range(100):  # 1 s with a torque that changes every sample
        u, t0 = 0.4 * math.sin(3.0 * k * ts), k * ts
        x_rk4 = np.array(period(x_rk4, u, t0)).ravel()
        sol = scipy.integrate.solve_ivp(
            _lever_arm_rhs(plant.physical_values, u, disturbance), (t0, t0 + ts), x_ref,
            method="DOP853", rtol=1e-12, atol=1e-13,
        )
        x_ref = sol.y[:, -1]
    # RK4 with 0.5 ms substeps: global error ~ (5e-4)^4 * O(|x^(5)|) ~ 1e-11 here; the
    # reference is accurate to ~1e-12; we require agreement to rtol 1e-10 (+1e-12 absolute).
    np.testing.assert_allclose(x_rk4, x_ref, rtol=1e-10, atol=1e-12)


def test_free_fall_conserves_energy():
    # u = 0, d = 0: I w^2 / 2 + (m1 g r1 - m2 g r2) sin(theta) is constant along solutions.
    plant = PlantModel(SPEC)
    p = plant.physical_values
    inertia = p["m1"] * p["r1"] ** 2 + p["m2"] * p["r2"] ** 2
    gravity = p["m1"] * p["g"] * p["r1"] - p["m2"] * p["g"] * p["r2"]
    step = plant.stepper(NoDisturbance(), 0.002)
    x1, x2 = 0.3, 0.0
    energy0 = 0.5 * inertia * x2**2 + gravity * math.sin(x1)
    drift = 0.0
    for k in range(5000):  # 10 s of swinging through the bottom (|w| up to ~4 rad/s)
        x1, x2 = step(x1, x2, 0.0, k * 0.002)
        drift = max(drift, abs(0.5 * inertia * x2**2 + gravity * math.sin(x1) - energy0))
    # RK4 energy error per unit time ~ dt^4: we allow 1e-12 J against |E0| ~ 0.06 J
    assert drift < 1e-12 * max(1.0, abs(energy0)), drift
    assert abs(x2) > 0.1  # it really moved


def test_eta_true_is_drift_plus_disturbance():
    plant = PlantModel(SPEC, {"r1": 1.2, "r2": 1.2})
    p = plant.physical_values
    x1 = np.array([0.0, 0.4, -1.0])
    t = np.array([0.0, 1.0, 2.0])
    gravity = p["m1"] * p["g"] * p["r1"] - p["m2"] * p["g"] * p["r2"]
    inertia = p["m1"] * p["r1"] ** 2 + p["m2"] * p["r2"] ** 2
    expected = -gravity * np.cos(x1) / inertia + 0.3 * np.sin(0.5 * t)
    np.testing.assert_allclose(plant.eta_true((x1, np.zeros(3)), t, Sinusoid()), expected, rtol=1e-14)
    assert plant.b_true == pytest.approx(1.0 / inertia, rel=1e-14)


def test_arm_length_error_needs_r1_r2():
    assert arm_length_error(SPEC, 0.2) == {"r1": 1.2, "r2": 1.2}
    with pytest.raises(SpecError, match="arm-length"):
        arm_length_error(load_spec("damped_pendulum"), 0.2)
    with pytest.raises(SpecError, match="not parameters"):
        PlantModel(SPEC, {"r3": 1.1})


def test_declared_error_scales_what_the_spec_declares_uncertain():
    from kappa.sim.plant import declared_error

    assert declared_error(SPEC) == {"r1": 1.2, "r2": 1.2}
    assert declared_error(SPEC, "lower") == {"r1": 0.8, "r2": 0.8}
    assert declared_error(load_spec("damped_pendulum")) == {"m": 1.1, "l": 1.05, "c": 1.5, "F_c": 1.5}
    assert declared_error(SPEC, "nominal") == {}


def test_a_plant_parameter_can_be_set_outright():
    plant = PlantModel(SPEC, {"r1": 1.2}, {"m2": 0.7})
    assert plant.physical_values["m2"] == 0.7 and plant.physical_values["r1"] == 0.14 * 1.2
    inertia = 0.5 * (0.14 * 1.2) ** 2 + 0.7 * 0.15**2
    assert plant.b_true == pytest.approx(1.0 / inertia, rel=1e-14)
    assert plant.describe() == "lever_arm (r1 x1.2, m2 = 0.7)"
    with pytest.raises(SpecError, match="both scaled and set"):
        PlantModel(SPEC, {"r1": 1.2}, {"r1": 0.2})


def test_default_substeps_keep_substep_at_most_half_ms():
    for ts in (0.001, 0.002, 0.005, 0.02, 0.0007):
        assert ts / default_substeps(ts) <= 0.5e-3 + 1e-15


# --------------------------------------------------------------------------- sensors
@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi))
def test_encoder_rounds_to_nearest_count(angle):
    encoder = Encoder()
    q = encoder.resolution_rad
    reading = encoder.read(angle)
    assert abs(reading - angle) <= q / 2 + 1e-15
    assert abs(reading / q - round(reading / q)) < 1e-9  # a whole number of counts
    assert Encoder(0.0).read(angle) == angle


def test_gyro_holds_between_its_samples():
    suite = SensorSuite(Encoder(0.0), Gyro(rate_hz=50.0))
    ts = 0.002
    suite.reset(ts)
    readings = [suite.read(k * ts, 0.0, float(k)).gyro for k in range(100)]  # rate = sample index
    # a fresh value every 10 control samples (50 Hz at 500 Hz), held in between
    expected = [float(10 * (k // 10)) for k in range(100)]
    assert readings == expected


def test_gyro_noise_is_seeded_and_has_the_stated_spread():
    def run(seed):
        gyro = Gyro(rate_hz=None, noise_std_rad_s=0.05, seed=seed)
        return np.array([gyro.read(k * 0.002, 1.0) for k in range(4000)])

    a = run(1)
    np.testing.assert_array_equal(a, run(1))
    assert not np.array_equal(a, run(2))
    assert np.mean(a) == pytest.approx(1.0, abs=4 * 0.05 / math.sqrt(4000))
    assert np.std(a) == pytest.approx(0.05, rel=0.05)


def test_measurement_delay_is_whole_samples():
    suite = SensorSuite(Encoder(0.0), None, measurement_delay_s=0.0061)  # rounds to 3 samples
    suite.reset(0.002)
    assert suite.delay_samples == 3
    ys = [suite.read(k * 0.002, float(k), 0.0) for k in range(8)]
    assert [m.position for m in ys] == [0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]
    assert ys[5].t == pytest.approx(0.01) and ys[5].gyro is None


def test_exact_suite():
    suite = SensorSuite.exact()
    suite.reset(0.002)
    m = suite.read(0.0, 0.123456789, -2.5)
    assert (m.position, m.gyro) == (0.123456789, -2.5)
    assert suite.read(0.002, 0.0, 7.0).gyro == 7.0


# --------------------------------------------------------------------------- runner
class _ProportionalTorque:
    """A bare PD torque law for runner tests: no bounds, no kappa."""

    label = "pd"
    sample_time = 0.002

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self.calls = 0

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        self.calls += 1
        return ControlOutput(5.0 * (reference.r - measurement.position) - 0.3 * measurement.gyro,
                             extras={"calls": self.calls})


def test_actuation_delay_shifts_the_applied_torque():
    trace = simulate(_ProportionalTorque(), PlantModel(SPEC), Step(0.5), 0.2, SensorSuite.exact(),
                     actuation_delay_s=0.004)
    assert len(trace.t) == 101 and trace.t[-1] == pytest.approx(0.2)
    np.testing.assert_array_equal(trace.u_applied[:2], 0.0)
    np.testing.assert_array_equal(trace.u_applied[2:], trace.u[:-2])
    np.testing.assert_array_equal(trace.extras["calls"], np.arange(1, 102))
    assert not trace.reports_kappa
    assert trace.meta["actuation_delay_samples"] == "2"


def test_torque_is_not_clamped_by_the_simulator():
    trace = simulate(_ProportionalTorque(), PlantModel(SPEC), Step(2.0), 0.1, SensorSuite.exact())
    assert trace.u[0] == pytest.approx(10.0)  # far beyond the 0.98 N m limit, passed as is
    assert run_metrics(trace, TORQUE_LIMIT)["saturated_fraction"] > 0.0


def test_kappa_controller_step_converges_and_metrics_exist():
    controller = KappaController(SPEC)
    trace = simulate(controller, PlantModel(SPEC), Step(1.0), 4.0, SensorSuite(Encoder(), Gyro(50.0)))
    metrics = run_metrics(trace, TORQUE_LIMIT)
    for key in ("rms_error_rad", "max_error_rad", "peak_torque_nm", "rms_torque_nm",
                "saturated_fraction", "wall_time_s"):
        assert key in metrics and math.isfinite(metrics[key])
    # the final error is at the encoder's scale (0.3 deg = 5.2 mrad), not the step's
    assert abs(trace.error[-1]) < 0.01
    assert metrics["max_error_rad"] == pytest.approx(1.0, abs=1e-3)  # the step itself at t = 0
    assert metrics["peak_torque_nm"] <= TORQUE_LIMIT * (1 + 1e-12)  # the law's own clamp
    assert 0.0 < metrics["saturated_fraction"] < 0.5
    assert 0.0 < trace.wall_time_s < trace.total_wall_time_s
    assert trace.reports_kappa and {"xh1", "xh2", "xh3"} <= set(trace.extras)
    assert np.min(trace.kappa) < 1.0  # the 1 rad step saturates at first
    assert math.isfinite(metrics["settling_time_2pct_s"]) and metrics["settling_time_2pct_s"] < 3.0


def test_closed_loop_error_follows_eq14():
    # Exact model in the law (model-assisted ESO), exact gyro and encoder, a small step that
    # never saturates: e'' + (2/h) e' + (2/h^2) e = 0, poles (-1 +- j)/h. Sampling with the ZOH
    # shifts the poles by O(Ts/h) = 1 % at Ts = 2 ms, h = 0.2 s; we allow 2 %.
    h = SPEC.tunable("prediction_time").default
    controller = KappaController(SPEC, options=ControllerOptions(model_assisted=True, velocity_source="gyro"))
    trace = simulate(controller, PlantModel(SPEC), Step(0.2), 3.0, SensorSuite.exact())
    assert np.all(trace.kappa == 1.0)
    sigma, wd = fit_error_dynamics(trace.t, trace.error)
    assert sigma == pytest.approx(1.0 / h, rel=0.02)
    assert wd == pytest.approx(1.0 / h, rel=0.02)


def test_eso_tracks_the_effective_perturbation_under_arm_length_error():
    # With arms 20 % long the true b is ~30 % below the nominal b the ESO uses, so xh3 converges
    # to eta_effective = f + d + (b_true - b_nom) u, not to eta = f + d: the difference is the
    # gain bias (~ 13 rad/s^2/(N m) * 0.2 N m here). Exact sensors, eps = 0.02 s, after 1 s.
    plant = PlantModel(SPEC, arm_length_error(SPEC, 0.2))
    trace = simulate(KappaController(SPEC), plant, PeriodicMultiSine(), 6.0, SensorSuite.exact(), Sinusoid())
    settled = trace.t > 1.0
    xh3 = trace.extras["xh3"][settled]
    assert np.max(np.abs(trace.eta_effective[settled] - xh3)) < 1.0
    assert np.max(np.abs(trace.eta[settled] - xh3)) > 2.0
    assert np.max(np.abs(trace.x2 - trace.extras["xh2"])[settled]) < 0.05


# --------------------------------------------------------------------------- metrics
def test_fit_error_dynamics_recovers_a_damped_sinusoid():
    sigma, wd = 4.3, 7.9
    t = np.arange(0.0, 3.0, 0.002) + 0.7  # the fit is relative to t[0]
    s = t - t[0]
    e = np.exp(-sigma * s) * (-0.8 * np.cos(wd * s) + 0.35 * np.sin(wd * s))
    fit_sigma, fit_wd = fit_error_dynamics(t, e)
    assert fit_sigma == pytest.approx(sigma, rel=1e-6)
    assert fit_wd == pytest.approx(wd, rel=1e-6)


def test_settling_time():
    t = np.linspace(0.0, 1.0, 11)
    e = np.array([1.0, 0.5, -0.3, 0.05, 0.01, -0.03, 0.01, 0.0, 0.0, 0.0, 0.0])
    assert settling_time(t, e, 0.02) == pytest.approx(0.6)
    assert settling_time(t, np.zeros(11), 0.02) == 0.0
    assert math.isnan(settling_time(t, np.ones(11), 0.02))


# --------------------------------------------------------------------------- plots
def test_plots_write_pngs(tmp_path):
    runs = [
        simulate(KappaController(SPEC, {"prediction_time": h}, label=f"h = {h}"), PlantModel(SPEC),
                 Step(1.0), 1.0, SensorSuite.exact())
        for h in (0.05, 0.2)
    ]
    runs.append(simulate(_ProportionalTorque(), PlantModel(SPEC), Step(1.0), 1.0, SensorSuite.exact()))
    for path in (plot_runs(runs, tmp_path / "runs.png", TORQUE_LIMIT, "step"),
                 plot_estimation(runs, tmp_path / "est.png"),
                 plot_estimation(runs, tmp_path / "est_eff.png", eta_signal="eta_effective")):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
