"""The DC motor in the plant (sim.motor, sim.plant) and the board's motor stage (sim.motor_drive):
against independent integrations and the motor equations, and the KKT clamp with the motor's
time-varying bounds (eq. 21, 22)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kappa.codegen.specs import load_spec
from kappa.sim.kappa_controller import KappaController
from kappa.sim.motor import DCMotor, tightened_bounds
from kappa.sim.motor_drive import MotorDrive
from kappa.sim.plant import PlantModel
from kappa.sim.references import Step
from kappa.sim.sensors import SensorSuite
from kappa.sim.simulate import simulate

WEAK = DCMotor(supply_voltage=3.0)   # stall torque 0.749 N m, below the lever arm's 0.98 N m


def test_board_defaults_and_stall_torque():
    """The defaults are the board's motor_* parameters; stall torque g kt (799/800) vs / r."""
    m = DCMotor()
    assert m.board_params() == {"motor_torque_constant": 0.1, "motor_resistance": 2.0,
                                "motor_supply_voltage": 12.0, "motor_gear_ratio": 5.0, "motor_backemf": 1.0}
    assert m.stall_torque == pytest.approx(5 * 0.1 * 12 / 2 * 799 / 800, rel=1e-12)
    assert DCMotor.from_board_params({"motor_gear_ratio": 12.0, "motor_backemf": 0}) == \
        DCMotor(gear_ratio=12.0, backemf=False)
    with pytest.raises(ValueError, match="resistance"):
        DCMotor(resistance=0.0)


def test_plant_with_motor_matches_an_independent_integration():
    """One period at constant duty: the RK4 plant with the motor inside against scipy's RK45 at
    1e-10 tolerance of x'' = f(x) + b g kt (d vs - kt g x2) / r, written from the spec's numbers
    (the lever arm's gravity torque and inertia). Agreement 1e-8: RK4 at 0.5 ms substeps."""
    spec = load_spec()
    p = {q.name: q.value for q in spec.physical}
    inertia = p["m1"] * p["r1"] ** 2 + p["m2"] * p["r2"] ** 2
    gravity = (p["m1"] * p["r1"] - p["m2"] * p["r2"]) * 9.81
    m = DCMotor(gear_ratio=7.0)

    def rhs(_, x, duty):
        tau = 7.0 * 0.1 / 2.0 * (duty * 12.0 - 0.1 * 7.0 * x[1])
        return [x[1], (tau - gravity * math.cos(x[0])) / inertia]

    step = PlantModel(spec, motor=m).stepper(sample_time=0.002)
    for x0, duty in (((0.2, 1.5), 0.3), ((-1.0, -4.0), -0.9), ((0.0, 0.0), 2.0)):   # 2.0: clipped at 799/800
        want = solve_ivp(rhs, (0, 0.002), x0, args=(min(duty, 799 / 800),), rtol=1e-11, atol=1e-12).y[:, -1]
        np.testing.assert_allclose(step(*x0, duty, 0.0), want, atol=1e-8)
    step.set_motor(DCMotor(gear_ratio=3.0))    # new values without a rebuild
    g = 3.0
    want = solve_ivp(lambda t, x: [x[1], (g * 0.1 / 2 * (0.5 * 12 - 0.1 * g * x[1]) - gravity * math.cos(x[0]))
                                   / inertia], (0, 0.002), (0.1, 2.0), rtol=1e-11, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(step(0.1, 2.0, 0.5, 0.0), want, atol=1e-8)


def test_tightened_bounds_stay_inside_the_declared_ones():
    assert tightened_bounds((-0.98, 0.98), (-0.7, 0.75)) == (-0.7, 0.75)
    assert tightened_bounds((-0.98, 0.98), (-3.0, 3.0)) == (-0.98, 0.98)
    assert tightened_bounds((-0.98, 0.98), (-5.0, -1.2)) == (-0.98, -0.98)   # driven fast forwards
    assert tightened_bounds((-0.98, 0.98), (1.5, 4.0)) == (0.98, 0.98)
    rng = np.random.default_rng(3)
    for lo_a, w in zip(rng.uniform(-5, 5, 500), rng.uniform(0, 6, 500)):
        lo, hi = tightened_bounds((-0.98, 0.98), (lo_a, lo_a + w))
        assert -0.98 <= lo <= hi <= 0.98


@pytest.fixture(scope="module")
def saturating_run():
    """A 1 rad step on the lever arm with a motor that stalls at 0.749 N m (3 V supply)."""
    spec = load_spec()
    drive = MotorDrive(KappaController(spec), WEAK)
    return simulate(drive, PlantModel(spec, motor=WEAK), Step(1.0), 2.0, SensorSuite())


def test_the_law_clamps_to_what_the_motor_delivers(saturating_run):
    """Eq. 21 with the motor's bounds: the torque asked for is inside [lo, hi] of the period, the
    duty is never clipped beyond half a count, the delivered-torque estimate equals the law's
    torque within half a count's torque (vs g kt / (r 800) = 0.94 mN m per count), and the torque
    the plant got at t_k (at its true rate) is within 0.03 N m of it (measured 0.026 right after the
    step): the board compensates the back-EMF (0.125 N m per rad/s here) with the ESO's rate
    estimate of the previous period, not the true rate."""
    tr = saturating_run
    ex = tr.extras
    assert np.all(tr.u >= ex["torque_bound_lo"] - 1e-12) and np.all(tr.u <= ex["torque_bound_hi"] + 1e-12)
    assert np.all(np.abs(tr.u) <= 0.98)
    count = 5 * 0.1 * 3.0 / (2.0 * 800)
    assert np.max(np.abs(ex["torque_delivered"] - tr.u)) <= 0.5 * count + 1e-6
    assert np.max(np.abs(tr.u_applied - tr.u)) < 0.03
    assert np.nanmax(tr.u) == pytest.approx(WEAK.stall_torque, abs=0.5 * count)   # at standstill


def test_duty_saturated_and_kappa_report_the_true_reduction(saturating_run):
    """Where the motor's bound is the active one, duty_saturated is 1 and kappa = u / u_unc < 1
    (eq. 22) with u the motor's torque; the run saturates for a while and then is not."""
    tr = saturating_run
    sat = tr.extras["duty_saturated"] > 0
    assert 0.005 < sat.mean() < 0.5, sat.mean()
    assert np.all(tr.kappa[sat] < 1.0)
    np.testing.assert_allclose(tr.kappa[sat], tr.u[sat] / tr.extras["u_unc"][sat], rtol=1e-9)
    at_motor_bound = np.isclose(tr.u, tr.extras["torque_bound_hi"]) & (tr.extras["torque_bound_hi"] < 0.98)
    assert np.array_equal(sat & (tr.u > 0), at_motor_bound & (tr.u > 0))
    assert np.all(tr.kappa[~sat & (np.abs(tr.u) < 0.98 - 1e-6)] == 1.0)
    assert abs(tr.x1[-1] - 1.0) < 0.01    # it gets there, slower


def test_without_the_motor_bound_the_request_exceeds_what_the_motor_delivers():
    """The same step with the ideal actuator asks for up to the declared 0.98 N m, more than the
    weak motor's 0.749: the motor stage is what tells the law."""
    spec = load_spec()
    tr = simulate(KappaController(spec), PlantModel(spec), Step(1.0), 0.5, SensorSuite())
    assert np.nanmax(tr.u) == pytest.approx(0.98, abs=1e-6)
    assert WEAK.stall_torque < 0.75


def test_a_plant_with_a_motor_needs_the_motor_stage():
    spec = load_spec()
    with pytest.raises(ValueError, match="MotorDrive"):
        simulate(KappaController(spec), PlantModel(spec, motor=WEAK), Step(1.0), 0.1, SensorSuite())


def test_an_experiment_chooses_the_motor(tmp_path):
    """plant.motor in an experiment file: the run's plant has that motor and its controller the
    board's motor stage; a bad value is refused with its key path."""
    from kappa.sim.experiment import load_experiment
    from kappa.sim.experiment_run import run_experiment

    path = tmp_path / "weak.toml"
    path.write_text('duration = 1.0\nreference = { kind = "step", amplitude = 1.0 }\n'
                    'controllers = [ { kind = "kappa" } ]\n[plant.motor]\nsupply_voltage = 3.0\n')
    run = run_experiment(load_experiment(path)).runs[0]
    assert "Vs 3 V" in run.trace.meta["plant"]
    assert np.nanmax(run.trace.u) == pytest.approx(WEAK.stall_torque, abs=1e-3)
    assert 0.0 < run.metrics["duty_saturated_fraction"] < 0.5
    path.write_text(path.read_text().replace("supply_voltage = 3.0", "supply_voltage = -3.0"))
    with pytest.raises(Exception, match="supply_voltage"):
        load_experiment(path)


def test_a_torque_bound_above_the_motor_warns_with_the_numbers():
    """0.98 N m against the 3 V motor's 5 x 0.1 x 3 x 0.99875 / 2 = 0.749 N m: one line with both
    and the motor's values; within the motor's reach, nothing."""
    from kappa.sim.motor import limit_warning

    line = limit_warning(0.98, WEAK)
    assert "0.98 N m" in line and "0.7491 N m" in line
    assert all(s in line for s in ("gear 5", "Kt 0.1", "supply 3 V", "R 2 ohm", "duty_saturated"))
    assert limit_warning(0.74, WEAK) is None
    assert limit_warning(0.98, DCMotor()) is None          # the default motor stalls at 2.996 N m
    assert limit_warning(-0.98, WEAK) is not None
