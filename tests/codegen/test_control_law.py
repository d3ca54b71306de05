"""The law of eq. 10-12 and 21-22 against independent minimisations of the paper's cost J."""

import casadi as ca
import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.observer import DISCRETISATIONS

RNG = np.random.default_rng(20240)


def predicted_error(u, state, h, b):
    """x1(t+h) - x1d(t+h) from the Taylor expansions of eq. 5-6, written out independently."""
    x1, x2, eta, r, rd, rdd = state
    x1_pred = x1 + h * x2 + h**2 / 2 * (eta + b * u)
    r_pred = r + h * rd + h**2 / 2 * rdd
    return x1_pred - r_pred


def random_state(spec):
    ranges = spec.ranges
    return (
        RNG.uniform(ranges["position"].min, ranges["position"].max),
        RNG.uniform(ranges["velocity"].min, ranges["velocity"].max),
        RNG.uniform(ranges["eta"].min, ranges["eta"].max) * 0.2,
        RNG.uniform(ranges["position"].min, ranges["position"].max),
        RNG.uniform(-2.0, 2.0),
        RNG.uniform(-10.0, 10.0),
    )


@pytest.fixture(scope="module")
def box_qp(spec):
    """min_u 1/2 e(t+h)^2 s.t. lo <= u <= hi, solved by casadi's active-set QP solver qrqp."""
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 7)  # x1, x2, eta, r, rd, rdd, h
    e = predicted_error(u, [p[i] for i in range(6)], p[6], spec.b_nominal)
    return ca.qpsol("kkt", "qrqp", {"x": u, "f": 0.5 * e**2, "p": p},
                    {"print_iter": False, "print_header": False, "error_on_fail": True})


def test_clamp_is_the_kkt_minimiser(spec, controller, box_qp):
    law = controller.law_constrained
    saturated = 0
    for _ in range(300):
        state = random_state(spec)
        h = RNG.uniform(0.02, 1.0)
        limit = RNG.uniform(0.05, 0.98)
        u, kappa = (float(v) for v in law(*state, h, -limit, limit))
        sol = box_qp(x0=0.0, p=[*state, h], lbx=-limit, ubx=limit)
        assert u == pytest.approx(float(sol["x"]), abs=1e-9)
        saturated += abs(u) >= limit
        assert 0.0 <= kappa <= 1.0
    assert 20 < saturated < 280, "the sample must exercise both the clamp and the interior"


def test_unconstrained_law_zeroes_the_predicted_error(spec, controller):
    for _ in range(100):
        state = random_state(spec)
        h = RNG.uniform(0.02, 1.0)
        u = float(controller.law_unconstrained(*state, h))
        scale = abs(predicted_error(0.0, state, h, spec.b_nominal)) + 1.0
        assert abs(predicted_error(u, state, h, spec.b_nominal)) <= 1e-12 * scale


def test_weighted_law_is_the_minimiser_of_j(spec, controller):
    b = spec.b_nominal
    for _ in range(100):
        state = random_state(spec)
        h, w = RNG.uniform(0.05, 1.0), RNG.uniform(0.0, 10.0)
        u = float(controller.law_weighted(*state, h, w))
        cost = lambda v: 0.5 * predicted_error(v, state, h, b) ** 2 + 0.5 * w * v**2
        found = scipy.optimize.minimize_scalar(cost, bracket=(u - 1, u + 1), tol=1e-14).x
        # J is quadratic with curvature c = (h^2 b / 2)^2 + w; Brent stops at ~sqrt(machine eps)
        # relative in the cost, i.e. ~1e-8 relative in u.
        assert u == pytest.approx(found, rel=1e-6, abs=1e-9)
        kappa_w = 1 / (1 + 4 * w / (h**4 * b**2))
        assert u == pytest.approx(kappa_w * float(controller.law_unconstrained(*state, h)), rel=1e-12)


def test_kappa_is_one_when_unsaturated_and_ratio_when_saturated(controller):
    law = controller.law_constrained
    # zero error: u_unc = 0, inside the bound
    assert float(law(0.5, 0.0, 0.0, 0.5, 0.0, 0.0, 0.2, -1, 1)[1]) == 1.0
    u_unc = float(controller.law_unconstrained(0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2))
    assert abs(u_unc) < 0.98
    assert float(law(0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2, -0.98, 0.98)[1]) == 1.0
    u_big = float(controller.law_unconstrained(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2))
    u, kappa = (float(v) for v in law(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2, -0.98, 0.98))
    assert u == -0.98 and kappa == pytest.approx(0.98 / abs(u_big), rel=1e-15)


finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(
    state=st.lists(st.floats(-1e4, 1e4, **finite), min_size=3, max_size=3),
    y=st.floats(-10, 10, **finite),
    gyro=st.floats(-1e3, 1e3, **finite),
    ref=st.lists(st.floats(-1e3, 1e3, **finite), min_size=3, max_size=3),
    h=st.floats(0.02, 1.0),
    eps=st.floats(0.005, 0.5),
    ts=st.floats(0.001, 0.02),
    limit=st.floats(0.0, 0.98),
    w=st.floats(0.0, 10.0),
    form=st.sampled_from(DISCRETISATIONS),
    model=st.booleans(),
    velocity=st.sampled_from(["observer", "gyro"]),
)
def test_torque_bound_holds_for_any_state_and_parameters(
    spec, state, y, gyro, ref, h, eps, ts, limit, w, form, model, velocity
):
    controller = _controller(spec, form, model, velocity)
    derived = controller.derived_values(
        {"prediction_time": h, "observer_eps": eps, "sample_time": ts, "torque_limit": limit,
         "control_weight": w})
    u, kappa, *_ = controller.step(state, y, gyro, *ref, derived)
    assert abs(float(u)) <= limit
    assert 0.0 <= float(kappa) <= 1.0


_CACHE: dict = {}


def _controller(spec, form, model, velocity):
    key = (form, model, velocity)
    if key not in _CACHE:
        _CACHE[key] = Controller(spec, ControllerOptions(form, model, velocity))
    return _CACHE[key]
