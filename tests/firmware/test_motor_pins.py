"""The motor on every path: sim, SIL and the emulated board's pins deliver the same torque when the
request exceeds what the motor can deliver, and the emulated motor follows the board's motor_*
parameters as they change (firmware/src/motor.c, control.c; host/pins.py; sim/motor.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kappa.codegen.specs import load_spec
from kappa.host.pins import PinPlant
from kappa.host.sil import SilController
from kappa.sim.kappa_controller import KappaController
from kappa.sim.motor import DCMotor
from kappa.sim.motor_drive import MotorDrive
from kappa.sim.plant import PlantModel
from kappa.sim.references import Step
from kappa.sim.sensors import Encoder, SensorSuite
from kappa.sim.simulate import simulate
from support.firmware import build_default, open_board

pytestmark = pytest.mark.avr

COUNTS_PER_REV = 4 * 600          # the board's default encoder, x4 decoding
RAD_PER_COUNT = 2 * math.pi / COUNTS_PER_REV
WEAK_SUPPLY = 3.0                 # V: stall torque 0.749 N m, below the lever arm's declared 0.98
DURATION = 1.5                    # s: the 1 rad step of reference_mode 0 (the default), settled
MARK_PARAMS_APPLIED = 14          # firmware/src/hal_system.h
TS_CYCLES = 32_000                # the default sample_time 2 ms at 16 MHz


@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.fixture(scope="module")
def three_ways(fw):
    """The default 1 rad step with a 3 V motor: Python law and SIL behind sim.motor_drive with the
    board's encoder quantisation, and the firmware through the pins."""
    spec = load_spec()
    motor = DCMotor(supply_voltage=WEAK_SUPPLY)
    runs = {name: simulate(MotorDrive(cls(spec), motor), PlantModel(spec, motor=motor), Step(1.0), DURATION,
                           SensorSuite(Encoder(RAD_PER_COUNT)))
            for name, cls in (("sim", KappaController), ("sil", SilController))}
    with PinPlant(spec) as plant:
        with open_board(fw, extra_args=plant.harness_args) as board:
            plant.start()
            board.param_set("heartbeat_timeout", 10.0)
            board.param_set("motor_supply_voltage", WEAK_SUPPLY)
            board.arm()
            plant.wait_until(DURATION, keepalive=board)
            board.disarm()
        runs["pins"] = plant.trace()
    return runs


def test_sim_sil_and_pins_deliver_the_same_saturated_torque(three_ways):
    """sim and SIL put the same PWM counts on the plant at every sample (their float64 and
    float32 laws differ by less than a count: identical torque and trajectory). Through the pins
    the torque the emulated motor delivers at each control instant is within 0.005 N m of sim's
    while the motor saturates (both at its stall-side limit, 0.7 % of it; the pins' torque is
    taken at the 0.5 ms plant period's start, the firmware's duty lands a step's work into its
    period), the motor is the limit (peak 0.749 N m, not the declared 0.98), and the arm angle
    stays within one encoder count of sim's throughout."""
    sim, sil, pins = three_ways["sim"], three_ways["sil"], three_ways["pins"]
    assert np.array_equal(sim.extras["duty"], sil.extras["duty"])
    assert np.array_equal(sim.x1, sil.x1)
    sat = sim.extras["duty_saturated"] > 0
    assert np.array_equal(sat, sil.extras["duty_saturated"] > 0)
    assert sat[:5].all() and 0.01 < sat.mean() < 0.5
    stall = DCMotor(supply_voltage=WEAK_SUPPLY).stall_torque
    assert max(np.nanmax(sim.u_applied), pins["tau"].max()) <= stall + 1e-9
    assert pins["tau"].max() == pytest.approx(stall, abs=0.01)
    t = sim.t
    tau_pins = np.interp(t, pins["t"], pins["tau"])
    window = sat & (t > 0.0)            # from the second sample: the pins' first period starts at release
    print(f"saturated {sat.mean():.3f} of the run; |pins - sim| torque there max"
          f" {np.abs(tau_pins - sim.u_applied)[window].max():.4f} N m")
    assert np.abs(tau_pins - sim.u_applied)[window].max() < 0.005
    x1_pins = np.interp(t, pins["t"], pins["x1"])
    assert np.abs(x1_pins - sim.x1).max() < RAD_PER_COUNT
    assert np.all(sim.kappa[sat] < 1.0)


def test_a_motor_parameter_change_reaches_the_emulated_motor_within_a_control_period(fw, tmp_path):
    """During a capture, motor_gear_ratio 5 -> 12 and motor_supply_voltage 12 -> 6: the plant's
    motor takes each new table within one control period (32000 cycles) of the firmware applying
    it (its PARAMS_APPLIED marker), and not before; then, armed, the torque the plant computes
    for the board's duty is the new motor's."""
    from kappa.host.telemetry_capture import Scheduled, capture

    spec = load_spec()
    with PinPlant(spec) as plant:
        with open_board(fw, extra_args=plant.harness_args) as board:
            plant.start()
            summary = capture(board, tmp_path / "cap.csv", 1.2, {}, schedule=[
                Scheduled(0.3, "set", "motor_gear_ratio", 12.0), Scheduled(0.7, "set", "motor_supply_voltage", 6.0)])
            board.param_set("heartbeat_timeout", 10.0)
            board.param_set("reference_amplitude", 0.3)
            board.arm()
            plant.wait_until(0.3, keepalive=board)
            board.disarm()
            markers = board.transport.board.markers()
        tr = plant.trace()
    assert summary["events"] >= 2 and summary["lost_frames"] == 0
    changes = [(c, p) for c, p in plant.param_log if p["motor_gear_ratio"] != 5.0 or p["motor_supply_voltage"] != 12.0]
    assert [(p["motor_gear_ratio"], p["motor_supply_voltage"]) for _, p in changes] == [(12.0, 12.0), (12.0, 6.0)]
    applied = [c for c, v in markers if v == MARK_PARAMS_APPLIED]
    for cycle, _ in changes:
        before = max(c for c in applied if c <= cycle)
        print(f"plant took the table {cycle - before} cycles after the firmware applied it")
        assert 0 < cycle - before <= TS_CYCLES
    motor = DCMotor(gear_ratio=12.0, supply_voltage=6.0, torque_constant=float(np.float32(0.1)))  # as stored
    driving = tr["duty"] != 0.0
    assert driving.sum() > 100
    # tau at each period's start: the new motor's torque at that duty and the previous period's rate
    x2_before = np.concatenate([[0.0], tr["x2"][:-1]])
    np.testing.assert_allclose(tr["tau"][driving], motor.torque(tr["duty"][driving], x2_before[driving]), rtol=1e-12, atol=1e-12)


def test_a_capture_of_the_saturating_step_reports_it(fw, tmp_path):
    """The same 1 rad step with the 3 V motor, captured: the telemetry's duty_saturated is set in
    the first records and kappa < 1 there (eq. 22 of the motor's torque: u = torque_delivered
    within a PWM count's torque, 0.94 mN m, plus the float32 rounding), the summary has the
    saturated fraction of the armed records and the capture's warning says it, and COUNTERS counts
    the saturated periods (at least decimation x the saturated records, less than the armed periods)."""
    from kappa.host.telemetry_capture import SaturationCount, capture
    from kappa.host.telemetry_log import read_capture

    spec = load_spec()
    with PinPlant(spec) as plant:
        with open_board(fw, extra_args=plant.harness_args) as board:
            plant.start()
            board.param_set("heartbeat_timeout", 10.0)
            board.param_set("motor_supply_voltage", WEAK_SUPPLY)
            board.param_set("telemetry_decimation", 1)
            summary = capture(board, tmp_path / "sat.csv", 1.0, {}, arm=True)
            counters = board.counters()
    cap = read_capture(tmp_path / "sat.csv")
    c = cap.columns
    armed = c["u"] != 0.0
    sat = c["duty_saturated"] != 0
    assert sat[armed][:10].all() and 0.0 < sat[armed].mean() < 0.5
    assert np.all(c["kappa"][sat] < 1.0)
    assert np.all(c["kappa"][armed & ~sat & (np.abs(c["u"]) < 0.98 - 1e-6)] == 1.0)
    count = 5 * 0.1 * WEAK_SUPPLY / (2.0 * 800)
    assert np.abs(c["torque_delivered"][sat] - c["u"][sat]).max() <= 0.5 * count + 1e-6
    fraction = summary["duty_saturated_fraction"]
    assert fraction == pytest.approx(sat[armed].sum() / armed.sum(), abs=0.01)
    line = SaturationCount.warning(summary)
    assert f"{100 * fraction:.1f} %" in line and "duty_saturated" in line
    assert sat.sum() <= counters["saturated_periods"] < counters["uptime_ms"] / 2
