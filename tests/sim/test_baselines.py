"""Baselines: each checked against the spec's own law, an independent solution or a closed form.

Tolerances are stated where they are used; the lever arm's physics is re-written here by hand
(not taken from the spec) wherever a test needs an independent model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kappa.codegen.controller import Controller
from kappa.codegen.specs import load_spec
from kappa.sim.baselines import (
    NMPC,
    AdaptiveBackstepping,
    ArduinoPID,
    ModelBasedLaw,
    VelocitySource,
    designed_polynomial,
    matched_gain,
    pid_gains,
)
from kappa.sim.disturbances import Sinusoid
from kappa.sim.interfaces import Measurement, ReferenceSample
from kappa.sim.plant import PlantModel, arm_length_error
from kappa.sim.references import Harmonic, PeriodicMultiSine, Step
from kappa.sim.sensors import Encoder, Gyro, SensorSuite
from kappa.sim.simulate import simulate

SPEC = load_spec("lever_arm")
LIMIT = 0.98  # [N m], the lever arm's torque limit
M1, M2, R1, R2, G = 0.5, 0.6, 0.14, 0.15, 9.81
INERTIA = M1 * R1**2 + M2 * R2**2  # [kg m^2]
GRAVITY = M1 * G * R1 - M2 * G * R2  # [N m] coefficient of cos(theta)
B = 1.0 / INERTIA


def f_nominal(theta: float) -> float:
    """Lever-arm drift -G cos(theta) / I [rad/s^2], written out independently of the spec."""
    return -GRAVITY * math.cos(theta) / INERTIA


def rk4_step(x: np.ndarray, u: float, ts: float, gravity: float = GRAVITY, inertia: float = INERTIA) -> np.ndarray:
    def f(s):
        return np.array([s[1], (u - gravity * math.cos(s[0])) / inertia])

    k1 = f(x)
    k2 = f(x + ts / 2 * k1)
    k3 = f(x + ts / 2 * k2)
    k4 = f(x + ts * k3)
    return x + ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


# --------------------------------------------------------------------------- velocity source
def test_difference_velocity_follows_a_ramp_with_first_order_lag():
    ts, rate = 0.01, 2.0  # [s], [rad/s]
    source = VelocitySource("difference", ts, cutoff_hz=10.0)
    source.reset(Measurement(0.0, 0.0))
    a = 1.0 - math.exp(-2 * math.pi * 10.0 * ts)
    for k in range(1, 30):
        v = source.update(Measurement(k * ts, rate * k * ts))
        assert v == pytest.approx(rate * (1.0 - (1.0 - a) ** k), rel=1e-12)


def test_gyro_velocity_needs_a_gyro():
    source = VelocitySource("gyro", 0.01)
    with pytest.raises(ValueError, match="no gyro"):
        source.update(Measurement(0.0, 0.1, None))


# --------------------------------------------------------------------------- model-based law
def test_unconstrained_law_equals_the_spec_function_with_nominal_eta():
    """Tolerance 1e-12 (relative, and absolute in N m): the same Function, eta by hand."""
    law = ModelBasedLaw(SPEC, {"prediction_time": 0.2}, mode="unconstrained")
    reference_law = Controller(SPEC).law_unconstrained
    rng = np.random.default_rng(1)
    for y, w, r, rd, rdd in rng.uniform([-3, -15, -3, -10, -50], [3, 15, 3, 10, 50], (100, 5)):
        law.reset(Measurement(0.0, y, w), ReferenceSample(r, rd, rdd))
        out = law.step(Measurement(0.0, y, w), ReferenceSample(r, rd, rdd))
        expected = float(reference_law(y, w, f_nominal(y), r, rd, rdd, 0.2))
        assert out.torque == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert out.kappa == 1.0
        assert out.extras["u_demand"] == out.torque


def test_unconstrained_mode_is_not_clamped():
    """Fig. 3: a 1 rad step with h = 0.05 s asks for far more than the limit."""
    law = ModelBasedLaw(SPEC, {"prediction_time": 0.05}, mode="unconstrained")
    m = Measurement(0.0, 0.0, 0.0)
    law.reset(m, ReferenceSample(1.0, 0.0, 0.0))
    assert law.step(m, ReferenceSample(1.0, 0.0, 0.0)).torque > 10 * LIMIT


def test_weighted_mode_is_eq_10_with_the_eq_11_factor():
    w, h = 1e-3, 0.2
    law = ModelBasedLaw(SPEC, {"control_weight": w, "prediction_time": h}, mode="weighted")
    m, ref = Measurement(0.0, 0.3, -0.5), ReferenceSample(0.8, 0.1, 0.2)
    law.reset(m, ref)
    out = law.step(m, ref)
    kappa_11 = 1.0 / (1.0 + 4.0 * w / (h**4 * B**2))
    assert out.kappa == pytest.approx(kappa_11, rel=1e-12)
    assert out.torque == pytest.approx(kappa_11 * out.extras["u_unc"], rel=1e-12)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    y=st.floats(-3.1, 3.1), gyro=st.floats(-20, 20), r=st.floats(-3.1, 3.1), rd=st.floats(-20, 20),
    rdd=st.floats(-100, 100), h=st.floats(0.02, 1.0), limit=st.floats(0.0, LIMIT),
    velocity=st.sampled_from(["gyro", "difference"]),
)
def test_constrained_law_never_exceeds_the_limit(y, gyro, r, rd, rdd, h, limit, velocity):
    law = ModelBasedLaw(SPEC, {"prediction_time": h, "torque_limit": limit}, velocity=velocity)
    law.reset(Measurement(0.0, 0.0, 0.0), ReferenceSample(r, rd, rdd))
    out = law.step(Measurement(0.01, y, gyro), ReferenceSample(r, rd, rdd))
    assert abs(out.torque) <= limit
    assert 0.0 <= out.kappa <= 1.0 + 1e-12
    assert out.torque == pytest.approx(min(max(out.extras["u_demand"], -limit), limit), abs=1e-15)


def test_exact_model_gives_the_error_dynamics_of_eq_14():
    """Exact plant, sensors and model, 2 ms ZOH: e'' + 2/h e' + 2/h^2 e = 0 to 2 % of e(0)."""
    h, ts = 0.2, 0.002
    law = ModelBasedLaw(SPEC, {"prediction_time": h, "sample_time": ts}, mode="unconstrained")
    ref = Harmonic(0.2, 0.2)
    trace = simulate(law, PlantModel(SPEC), ref, 3.0, SensorSuite.exact(), x0=(0.1, 0.0))
    e0, de0 = 0.1, -0.2 * 2 * math.pi * 0.2
    sigma = wd = 1.0 / h  # poles (-1 +- j)/h
    t = trace.t
    expected = np.exp(-sigma * t) * (e0 * np.cos(wd * t) + (de0 + sigma * e0) / wd * np.sin(wd * t))
    assert np.max(np.abs(trace.error - expected)) < 0.02 * e0


# --------------------------------------------------------------------------- NMPC
REF = Harmonic(0.5, 0.5)
T0 = 0.3  # [s]; r = 0.405 rad, r' = 0.92 rad/s there
STATES = [(0.0, 0.0), (1.0, 2.0), (0.40, 0.9), (0.41, 0.95), (0.395, 0.92), (0.42, 0.8)]


@pytest.fixture(scope="module")
def nmpc_pair() -> dict[str, NMPC]:
    return {s: NMPC(SPEC, REF, {"sample_time": 0.01}, solver=s) for s in ("ipopt", "sqpmethod")}


def independent_nmpc_moves(state, t0, ts=0.01, horizon=10, control_horizon=5, input_weight=1e-6):
    """The same NLP by scipy's L-BFGS-B on a hand-written RK4 lever arm."""
    preview = [REF.sample(t0 + k * ts).r for k in range(1, horizon + 1)]

    def cost(moves):
        x, total = np.asarray(state, dtype=float), 0.0
        for k in range(horizon):
            u = moves[min(k, control_horizon - 1)]
            x = rk4_step(x, u, ts)
            total += (x[0] - preview[k]) ** 2 + input_weight * u**2
        return total / (B * ts**2) ** 2

    res = scipy.optimize.minimize(cost, np.zeros(control_horizon), method="L-BFGS-B",
                                  bounds=[(-LIMIT, LIMIT)] * control_horizon,
                                  options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 5000})
    return res.x


@pytest.mark.parametrize("state", STATES)
def test_nmpc_solvers_agree_with_each_other_and_an_independent_solution(nmpc_pair, state):
    """ipopt vs sqpmethod: all moves to 1e-4 N m; vs scipy on a hand model: 1e-4 N m."""
    moves = {}
    for name, controller in nmpc_pair.items():
        controller.reset(Measurement(0.0, 0.0, 0.0), REF.sample(0.0))  # cold start
        moves[name] = controller.solve(T0, state)
        assert np.all(moves[name] >= -LIMIT - 1e-7) and np.all(moves[name] <= LIMIT + 1e-7)
    np.testing.assert_allclose(moves["ipopt"], moves["sqpmethod"], atol=1e-4)
    np.testing.assert_allclose(moves["sqpmethod"], independent_nmpc_moves(state, T0), atol=1e-4)


@pytest.mark.parametrize("solver", ["sqpmethod", "ipopt"])
def test_nmpc_with_full_control_horizon_holds_an_equilibrium(solver):
    """At rest on a constant reference with 30 free moves the optimum holds G cos(theta).

    Without a u^2 weight every move is the holding torque (zero cost): sqpmethod gets all 30 to
    1e-6 N m; ipopt stops at its 1e-8 tolerance with an alternating pattern in the tail (a
    direction the tracked angles barely see), so only its first move, the applied one, is held
    to 1e-4 N m. With the default 1e-6 weight the first move stays within 1e-4 N m for both."""
    theta = 0.5
    ref = Step(theta, t0=-1.0)
    hold = GRAVITY * math.cos(theta)
    for weight in (0.0, None):
        nmpc = NMPC(SPEC, ref, {"sample_time": 0.01}, horizon=30, control_horizon=30, solver=solver,
                    input_weight=weight)
        moves = nmpc.solve(0.0, (theta, 0.0))
        assert moves[0] == pytest.approx(hold, abs=1e-4)
        if weight == 0.0 and solver == "sqpmethod":
            np.testing.assert_allclose(moves, hold, atol=1e-6)


def test_nmpc_uses_the_given_model_values():
    theta, r_scale = 0.5, 1.2
    ref = Step(theta, t0=-1.0)
    controller = NMPC(SPEC, ref, {"sample_time": 0.01}, model={"r1": R1 * r_scale, "r2": R2 * r_scale},
                      input_weight=0.0)
    moves = controller.solve(0.0, (theta, 0.0))
    np.testing.assert_allclose(moves, GRAVITY * r_scale * math.cos(theta), atol=1e-6)


def test_nmpc_refuses_bad_horizons_and_unknown_parameters():
    with pytest.raises(ValueError, match="control_horizon"):
        NMPC(SPEC, REF, horizon=10, control_horizon=11)
    with pytest.raises(ValueError, match="unknown physical"):
        NMPC(SPEC, REF, model={"r3": 1.0})


def test_nmpc_records_one_solve_time_per_step(nmpc_pair):
    controller = nmpc_pair["sqpmethod"]
    trace = simulate(controller, PlantModel(SPEC), REF, 0.5, SensorSuite.exact())
    summary = controller.solve_time_summary()
    assert summary["count"] == len(trace.t) == len(controller.solve_time_s)
    assert 0.0 < summary["median"] <= summary["max"]
    assert np.all(np.isfinite(trace.extras["u_demand"]))


# --------------------------------------------------------------------------- backstepping
def test_backstepping_gain_matches_the_laws_natural_frequency():
    h = 0.2
    c = matched_gain(h)
    assert c == pytest.approx(7.0, rel=1e-12)
    poles = np.linalg.eigvals(np.array([[-c, 1.0], [-1.0, -c]]))
    np.testing.assert_allclose(np.abs(poles), math.sqrt(2.0) / h, rtol=1e-12)


def test_backstepping_update_laws_cancel_the_parameter_terms_of_v_dot():
    """V' = -c1 z1^2 - c2 z2^2 exactly (d = 0, unsaturated), for unknown theta and b: 1e-9 rel."""
    ts = 0.002
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(200):
        ctrl = AdaptiveBackstepping(SPEC, {"sample_time": ts}, c1=6.0, c2=8.0, theta_gain=3.0, p_gain=2e-3)
        x1, x2, r, rd, rdd = rng.uniform([-1.5, -2, -1.5, -2, -5], [1.5, 2, 1.5, 2, 5])
        x1 = r + rng.uniform(-0.02, 0.02)
        x2 = rd + rng.uniform(-0.1, 0.1)
        theta_true, b_true = rng.uniform(0.6, 1.4), B * rng.uniform(0.6, 1.4)
        m, ref = Measurement(0.0, x1, x2), ReferenceSample(r, rd, rdd)
        ctrl.reset(m, ref)
        ctrl.theta_hat, ctrl.p_hat = rng.uniform(0.7, 1.3), ctrl.p_nominal * rng.uniform(0.7, 1.3)
        theta0, p0 = ctrl.theta_hat, ctrl.p_hat
        out = ctrl.step(m, ref)
        if out.torque != out.extras["u_demand"]:
            continue  # saturated: the identity needs u = p_hat u_bar
        checked += 1
        phi = f_nominal(x1)
        x2_dot = theta_true * phi + b_true * out.torque
        z1, z2 = x1 - r, x2 + ctrl.c1 * (x1 - r) - rd
        z1_dot, z2_dot = x2 - rd, x2_dot + ctrl.c1 * (x2 - rd) - rdd
        theta_dot, p_dot = (ctrl.theta_hat - theta0) / ts, (ctrl.p_hat - p0) / ts
        v_dot = (z1 * z1_dot + z2 * z2_dot
                 - (theta_true - theta0) * theta_dot / ctrl.theta_gain
                 - abs(b_true) * (1.0 / b_true - p0) * p_dot / ctrl.p_gain)
        expected = -ctrl.c1 * z1**2 - ctrl.c2 * z2**2
        assert v_dot == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert checked > 100


def test_backstepping_tracks_a_harmonic_on_the_nominal_plant():
    """Nominal plant, exact sensors, no d: |e| < 1e-3 rad after 10 s; the estimates stay bounded
    away from their clamps (the start-up transient moves theta_hat to about -0.5 and back: no
    persistent excitation forces it to the true 1, and tracking does not need it to)."""
    ctrl = AdaptiveBackstepping(SPEC, {"sample_time": 0.01})
    trace = simulate(ctrl, PlantModel(SPEC), Harmonic(0.8, 0.3), 20.0, SensorSuite.exact())
    late = trace.t >= 10.0
    assert np.max(np.abs(trace.error[late])) < 1e-3
    theta_hat = trace.extras["theta_hat"]
    p_ratio = trace.extras["p_hat"] / ctrl.p_nominal
    assert np.all((theta_hat > -1.0) & (theta_hat < 2.0))
    assert np.all((p_ratio > 0.5) & (p_ratio < 2.0))
    assert np.ptp(theta_hat[late]) < 0.1 and np.ptp(p_ratio[late]) < 0.1  # settled


def test_backstepping_adaptation_helps_under_model_error():
    """Fig. 13 setting (20 % arm error, d, encoder, 50 Hz gyro): adaptation beats none; bounded."""
    plant = PlantModel(SPEC, arm_length_error(SPEC, 0.2))
    sensors = SensorSuite(Encoder(), Gyro(50.0))
    ref, tun = PeriodicMultiSine(), {"sample_time": 0.01}
    runs = {}
    for name, gains in {"adaptive": {}, "frozen": {"theta_gain": 0.0, "p_gain": 0.0}}.items():
        ctrl = AdaptiveBackstepping(SPEC, tun, **gains)
        trace = simulate(ctrl, plant, ref, 20.0, sensors, Sinusoid())
        runs[name] = float(np.sqrt(np.mean(trace.error[trace.t >= 10.0] ** 2)))
        lo, hi = ctrl.p_bounds
        assert np.all((trace.extras["p_hat"] >= lo) & (trace.extras["p_hat"] <= hi))
        assert np.all(np.abs(trace.extras["theta_hat"]) <= 4.0)
    assert runs["adaptive"] < 0.5 * runs["frozen"]


# --------------------------------------------------------------------------- PID
@pytest.mark.parametrize("h", [0.1, 0.2, 0.4])
def test_pid_closed_loop_polynomial_is_the_designed_one(h):
    """s^3 + b Kd s^2 + b Kp s + b Ki from the gains vs (s + 1/h)(s^2 + 2s/h + 2/h^2): 1e-12 rel."""
    pid = ArduinoPID(SPEC, {"prediction_time": h})
    from_gains = np.array([1.0, B * pid.Kd, B * pid.Kp, B * pid.Ki])
    roots = [-1.0 / h, (-1 + 1j) / h, (-1 - 1j) / h]
    np.testing.assert_allclose(from_gains, np.poly(roots).real, rtol=1e-12)
    np.testing.assert_allclose(designed_polynomial(h), np.poly(roots).real, rtol=1e-12)
    assert pid.ki == pytest.approx(pid.Ki * pid.sample_time) and pid.kd == pytest.approx(pid.Kd / pid.sample_time)


def test_pid_gains_by_hand_for_the_lever_arm():
    kp, ki, kd = pid_gains(B, 0.2)
    assert (kp, ki, kd) == pytest.approx((4 / (B * 0.04), 2 / (B * 0.008), 3 / (B * 0.2)), rel=1e-12)


def test_pid_has_no_derivative_kick_and_a_clamped_integral():
    pid = ArduinoPID(SPEC, {"sample_time": 0.01}, derivative_cutoff_hz=None)
    m = Measurement(0.0, 0.0)
    pid.reset(m, ReferenceSample(0.0, 0.0, 0.0))
    out = pid.step(m, ReferenceSample(0.1, 0.0, 0.0))  # a step in r, y unchanged
    assert out.torque == pytest.approx((pid.kp + pid.ki) * 0.1, rel=1e-12)
    for k in range(2000):  # a large error held: the integral winds only up to the limit
        out = pid.step(Measurement(k * 0.01, 0.0), ReferenceSample(1.0, 0.0, 0.0))
        assert pid.output_sum <= LIMIT and abs(out.torque) <= LIMIT
    assert pid.output_sum == LIMIT
    out = pid.step(Measurement(20.0, 0.0), ReferenceSample(-1.0, 0.0, 0.0))
    assert out.torque < 0.0  # no wound-up integral to unwind first


def test_pid_removes_the_gravity_offset():
    pid = ArduinoPID(SPEC, {"sample_time": 0.01})
    trace = simulate(pid, PlantModel(SPEC), Step(0.3), 12.0, SensorSuite.exact())
    assert abs(trace.error[-1]) < 1e-3


# --------------------------------------------------------------------------- all baselines
def saturating_baselines(ref, tun):
    return [
        ModelBasedLaw(SPEC, tun),
        ModelBasedLaw(SPEC, tun, velocity="difference"),
        NMPC(SPEC, ref, tun, solver="sqpmethod"),
        NMPC(SPEC, ref, tun, solver="ipopt"),
        AdaptiveBackstepping(SPEC, tun),
        AdaptiveBackstepping(SPEC, tun, velocity="difference"),
        ArduinoPID(SPEC, tun),
        ArduinoPID(SPEC, tun, derivative_cutoff_hz=None),
    ]


@pytest.mark.parametrize("ref", [Step(1.5), PeriodicMultiSine(((1.0, 0.5), (0.3, 1.5)))], ids=["step", "fast"])
def test_every_baseline_keeps_the_torque_within_the_limit(ref):
    """Fig. 12 conditions on demanding references; the demand exceeds the limit, u never does."""
    tun = {"sample_time": 0.01}
    plant = PlantModel(SPEC, arm_length_error(SPEC, 0.2))
    sensors = SensorSuite(Encoder(), Gyro(50.0))
    for controller in saturating_baselines(ref, tun):
        trace = simulate(controller, plant, ref, 4.0, sensors, Sinusoid())
        assert trace.diverged_at_s is None, controller.label
        assert np.max(np.abs(trace.u)) <= LIMIT, controller.label
        if isinstance(controller, NMPC):  # its demand is the bounded optimum: the bound is active
            assert np.max(np.abs(trace.u)) >= LIMIT - 1e-6, controller.label
        else:
            assert np.max(np.abs(trace.extras["u_demand"])) > LIMIT, controller.label


def test_nmpc_preview_is_the_reference_on_and_off_its_sample_grid():
    """The block-cached preview equals N direct samples (1e-12 rad), also after a jump in t."""
    controller = NMPC(SPEC, REF, {"sample_time": 0.01})
    for t in [0.0, 0.01, 0.02, 4.99, 5.0, 5.01, 5.015, 0.3, 12.0]:
        expected = [REF.sample(t + k * 0.01).r for k in range(1, 11)]
        np.testing.assert_allclose(controller.preview(t), expected, atol=1e-12)
