"""The ESO of eq. 41-45 and its discretisations, against closed forms and scipy.linalg.expm."""

import casadi as ca
import numpy as np
import pytest

from kappa.codegen import observer
from kappa.codegen.controller import Controller, ControllerOptions

TS = 0.002  # the default control period [s]
B = 42.918  # an input gain [1/(kg m^2)] (the lever arm's); the third state is eta / B


def to_torque_units(phi: np.ndarray, g_accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, G) of the acceleration-unit model in the module's state (x1, x2, eta / b) and with
    the torque as input: the similarity S = diag(1, 1, 1/b), and v = b * torque."""
    s = np.diag([1.0, 1.0, 1.0 / B])
    return s @ phi @ np.linalg.inv(s), s @ g_accel * B


def char_poly_of(matrix: np.ndarray) -> np.ndarray:
    return np.poly(matrix)


def update_matrix(form: str, eps: float, ts: float) -> np.ndarray:
    """d(prior_next)/d(prior) with y = v = 0 from the SX update itself (not from our matrices)."""
    prior = ca.SX.sym("prior", 3)
    c = {k: ca.DM(ca.evalf(v)) for k, v in observer.constants(form, eps, ts, B).items()}
    xh = observer.estimate(form, prior, 0.0, c)
    nxt = observer.update(form, prior, xh, 0.0, 0.0, c)
    return np.array(ca.evalf(ca.jacobian(nxt, prior)))


@pytest.mark.parametrize("eps", [0.1, 0.02, 0.01, 0.005])
def test_continuous_error_dynamics_have_the_triple_pole(controller, eps):
    # Jacobian of the ESO Function w.r.t. its state: the error dynamics matrix of eq. 42
    fn = controller.eso_continuous
    xh, y, u = ca.SX.sym("xh", 3), ca.SX.sym("y"), ca.SX.sym("u")
    jac = np.array(ca.evalf(ca.substitute(ca.jacobian(fn(xh, y, u, eps), xh), ca.vertcat(xh, y, u), ca.DM.zeros(5))))
    # characteristic polynomial (s + 1/eps)^3, coefficient by coefficient (eigenvalues of a triple
    # root are ill-conditioned; the coefficients are not)
    expected = np.poly([-1 / eps] * 3)
    np.testing.assert_allclose(char_poly_of(jac), expected, rtol=1e-12)


def test_eso_has_the_b_u_term(controller, spec):
    # eq. 41 as printed omits b u in xh2'; with it, xh2' grows by b per unit torque
    d0 = np.array(controller.eso_continuous([0, 0, 0], 0.0, 0.0, 0.02)).ravel()
    d1 = np.array(controller.eso_continuous([0, 0, 0], 0.0, 1.0, 0.02)).ravel()
    np.testing.assert_allclose(d1 - d0, [0, spec.b_nominal, 0], rtol=1e-15)


@pytest.mark.parametrize("form", ["zoh", "current"])
def test_prediction_is_the_exact_zoh_model_from_scipy_expm(form):
    """With the correction gains zeroed, the update is expm of the triple integrator (held torque)."""
    eps = 0.02
    prior, v = ca.SX.sym("prior", 3), ca.SX.sym("v")
    c = {k: ca.DM(ca.evalf(val)) for k, val in observer.constants(form, eps, TS, B).items()}
    for k in c:
        if k.startswith(("obs_lc", "obs_lp")):
            c[k] = ca.DM(0.0)
    nxt = observer.update(form, prior, prior, 0.0, v, c)
    phi = np.array(ca.evalf(ca.jacobian(nxt, prior)))
    gv = np.array(ca.evalf(ca.jacobian(nxt, v))).ravel()
    phi_accel, gv_accel, gy_ref = observer.discrete_matrices("model", eps, TS)
    phi_ref, gv_ref = to_torque_units(phi_accel, gv_accel)
    np.testing.assert_allclose(phi, phi_ref, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(gv, gv_ref, rtol=1e-12, atol=1e-16)
    assert np.all(gy_ref == 0)
    np.testing.assert_allclose(phi_accel, [[1, TS, TS**2 / 2], [0, 1, TS], [0, 0, 1]], rtol=1e-13)


def test_exact_zoh_of_the_continuous_eso_is_biased_under_motion():
    """Why `zoh` discretises the model instead: the ZOH of the ESO itself drifts on a parabola.

    y = a t^2 / 2 (constant eta = a): the continuous ESO recovers a; the ZOH of the continuous
    ESO (exact for staircase inputs only) leaves a bias in xh3 proportional to the velocity.
    """
    a, eps = 3.0, 0.005
    phi, _, gy = observer.discrete_matrices("continuous_zoh", eps, TS)
    x = np.zeros(3)
    for k in range(500):
        x = phi @ x + gy * (0.5 * a * (k * TS) ** 2)
    velocity = a * 499 * TS
    bias_per_velocity = (x[2] - a) / velocity
    assert bias_per_velocity < -1.0  # about -2.6 (rad/s^2)/(rad/s): far from usable
    # the same measurements through the `zoh` form of this module: unbiased
    prior, c = np.zeros(3), {k: float(ca.evalf(v)) for k, v in observer.constants("zoh", eps, TS, B).items()}
    for k in range(500):
        prior = np.array(ca.evalf(observer.update("zoh", ca.DM(prior), None, 0.5 * a * (k * TS) ** 2, 0.0, c))).ravel()
    assert prior[2] * B == pytest.approx(a, rel=1e-9)  # the third state is eta / b


@pytest.mark.parametrize("eps", [0.1, 0.02, 0.005, 0.0011, 0.0009, 0.0005])
def test_zoh_and_current_place_poles_at_exp_minus_ts_over_eps(eps):
    beta = np.exp(-TS / eps)
    for form in ("zoh", "current"):
        np.testing.assert_allclose(char_poly_of(update_matrix(form, eps, TS)), np.poly([beta] * 3),
                                   rtol=1e-9, atol=1e-12)


def test_forward_euler_loses_stability_at_ts_over_two():
    """Euler's error matrix I + Ts Ac has the triple eigenvalue 1 - Ts/eps: stable iff eps > Ts/2."""
    eps_edge = TS / 2
    for eps in (0.02, 0.01, 0.0011, 0.0009, 0.0005):
        m = update_matrix("euler", eps, TS)
        np.testing.assert_allclose(char_poly_of(m), np.poly([1 - TS / eps] * 3), rtol=1e-9, atol=1e-9)
        radius = abs(1 - TS / eps)
        assert (radius < 1) == (eps > eps_edge)
        # the iteration itself: an initial error of 1 rad grows or decays as the radius says
        err = np.array([1.0, 0.0, 0.0])
        for _ in range(300):
            err = m @ err
        if eps > eps_edge:
            assert np.abs(err).max() < 1e-3 * max(1.0, 1 / eps**3)
        else:
            assert np.abs(err).max() > 1e6
    # and ZOH at the same, unstable-for-Euler eps converges
    m = update_matrix("zoh", 0.0005, TS)
    err = np.array([1.0, 0.0, 0.0])
    for _ in range(300):
        err = m @ err
    assert np.abs(err).max() < 1e-20


@pytest.mark.parametrize("form", observer.DISCRETISATIONS)
def test_discrete_eso_recovers_a_constant_perturbation(spec, form):
    """Sampled exactly from x'' = eta + b u with u held, the exact forms converge to eta exactly."""
    eps, ts, eta, b = 0.02, TS, 3.0, spec.b_nominal
    ctl = Controller(spec, ControllerOptions(discretisation=form))
    derived = ctl.derived_values({"observer_eps": eps, "sample_time": ts, "torque_limit": 0.0})
    # torque_limit 0: u = 0, so the plant is a pure double integrator driven by eta
    x = np.array([0.1, 0.0])
    state = ctl.initial_state(0.0)
    for _ in range(int(1.0 / ts)):
        u, _, state, _, xh = ctl.step(state, x[0], 0.0, 0.0, 0.0, 0.0, derived)
        assert float(u) == 0.0
        x = np.array([x[0] + ts * x[1] + ts**2 / 2 * eta, x[1] + ts * eta])
    eta_estimate = float(np.array(xh).ravel()[2]) * b  # the third state is eta / b
    if form == "euler":
        # Euler is not exact for a ramp in velocity: a bias of order Ts/eps remains (stated: 5 %)
        assert eta_estimate == pytest.approx(eta, rel=0.05)
    else:
        assert eta_estimate == pytest.approx(eta, rel=1e-6)


# --------------------------------------------------------------------------- innovation limit
def _estimate_and_update(form: str, prior: np.ndarray, y: float, limit: float | None) -> np.ndarray:
    c = {k: ca.DM(ca.evalf(v)) for k, v in observer.constants(form, 0.02, TS, B).items()}
    est = observer.estimate(form, ca.DM(prior), y, c, limit)
    nxt = observer.update(form, ca.DM(prior), est, y, 0.2, c, limit)
    return np.concatenate([np.array(ca.evalf(est)).ravel(), np.array(ca.evalf(nxt)).ravel()])


@pytest.mark.parametrize("form", observer.DISCRETISATIONS)
def test_innovation_limit_clamps_what_the_gains_see(form):
    """y enters every form only through the innovation y - x1: past the limit the ESO moves
    exactly as for a measurement at x1 +- limit without a limit, inside it exactly as without."""
    limit, prior = 0.05, np.array([0.3, -1.2, 0.04])
    for innovation in (0.5, -2.0, 0.0501, -7.0):
        clamped = _estimate_and_update(form, prior, prior[0] + innovation, limit)
        at_limit = _estimate_and_update(form, prior, prior[0] + np.sign(innovation) * limit, None)
        np.testing.assert_allclose(clamped, at_limit, rtol=1e-15, atol=1e-15)
        assert not np.allclose(clamped, _estimate_and_update(form, prior, prior[0] + innovation, None))
    for innovation in (0.0, 0.049, -0.05, 1e-4):
        y = prior[0] + innovation
        assert np.array_equal(_estimate_and_update(form, prior, y, limit), _estimate_and_update(form, prior, y, None))


@pytest.mark.slow
def test_innovation_limit_never_acts_in_the_papers_scenarios():
    """Every kappa run of every scenario is the same, sample for sample, with the default limit
    (0.05 rad) and without one: the clamp is inactive wherever the paper's ESO is reproduced.
    (At 0.02 rad it would act in fig. 10's eps = 0.1 run: the slow observer's innovation peaks
    between the two.)"""
    from dataclasses import replace

    from kappa.codegen.controller import DEFAULT_INNOVATION_LIMIT
    from kappa.sim.kappa_controller import KappaController
    from kappa.sim.scenarios import SCENARIOS, run_scenario

    def unlimited(spec, tunables, options, label):
        options = options or ControllerOptions()
        assert options.innovation_limit == DEFAULT_INNOVATION_LIMIT
        return KappaController(spec, tunables, replace(options, innovation_limit=None), label)

    compared = set()
    for name in SCENARIOS:
        limited, paper = run_scenario(name), run_scenario(name, kappa_backend=unlimited)
        for a, b in zip(limited.runs, paper.runs):
            if a.controller_kind == "kappa":
                assert np.array_equal(a.trace.x1, b.trace.x1) and np.array_equal(a.trace.u, b.trace.u), (name, a.label)
                compared.add(name)
    assert compared == set(SCENARIOS) - {"fig3"}  # fig. 3 is the unconstrained law without an ESO
