"""Full-peripheral loop: the real firmware drives the lever arm through the emulated board's
pins (H-bridge PWM and direction out, quadrature encoder in), the plant on the host in lockstep
(host/pins.py, firmware/emulator/plant_link.c)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kappa.codegen.specs import load_spec
from kappa.host.emulator import F_CPU_HZ
from kappa.host.pins import PinPlant
from kappa.host.sil import SilController
from kappa.sim.plant import PlantModel
from kappa.sim.references import make_reference
from kappa.sim.sensors import Encoder, SensorSuite
from kappa.sim.simulate import simulate
from support.firmware import build_default, open_board

pytestmark = pytest.mark.avr

DURATION = 10.0          # one period of the default periodic path
COUNTS_PER_REV = 4 * 600  # HN3806 600 PPR, x4 decoding (the board's defaults)


@pytest.fixture(scope="module")
def fw():
    return build_default()


def test_periodic_path_through_the_pins_within_twice_sil(fw):
    spec = load_spec()
    reference = make_reference("periodic")
    sil = simulate(SilController(spec), PlantModel(spec), reference, DURATION,
                   SensorSuite(Encoder(2 * math.pi / COUNTS_PER_REV)))
    rms_sil = float(np.sqrt(np.mean((sil.x1 - sil.r) ** 2)))
    with PinPlant(spec) as plant:
        with open_board(fw, extra_args=plant.harness_args) as board:
            plant.start()
            board.param_set("heartbeat_timeout", 10.0)
            board.param_set("reference_mode", 2)          # = sim.references.PeriodicMultiSine()
            board.arm()
            plant.wait_until(DURATION, keepalive=board)
            board.disarm()
            counters = board.counters()
        tr = plant.trace()
    rms_pins = plant.tracking_rms(reference, DURATION)
    keep = tr["t"] <= DURATION
    print(f"full-peripheral RMS {rms_pins:.5f} rad, SIL with the same quantisation {rms_sil:.5f} rad")
    assert rms_pins <= 2 * rms_sil, (rms_pins, rms_sil)
    assert counters["overruns"] == 0
    # the encoder the firmware decoded followed the arm to the count
    np.testing.assert_allclose(tr["count"][keep][1:], np.round(tr["x1"][keep][:-1] * COUNTS_PER_REV / (2 * math.pi)),
                               atol=1)
    assert np.abs(tr["tau"][keep]).max() <= 0.98 + 0.05     # the motor model's torque at the pins


def test_heartbeat_loss_zeroes_the_pwm_pins_within_two_periods(fw):
    timeout, ts = 0.1, 0.002
    spec = load_spec()
    with PinPlant(spec) as plant:
        with open_board(fw, extra_args=plant.harness_args) as board:
            emulated = board.transport.board
            plant.start()
            board.param_set("heartbeat_timeout", timeout)
            board.param_set("reference_amplitude", 0.5)
            board.arm()                                   # then silence
            plant.wait_until(timeout + 0.1)
            markers = emulated.markers()
        log = np.array(plant.duty_log)
    arm = next(c for c, v in markers if v == 8)
    last_frame = max(c for c, v in markers if v == 4 and c <= arm + 2000)
    assert np.all(log[log[:, 0] < arm, 1] == 0.0)           # output is zero unless armed
    driving = log[(log[:, 0] > arm) & (log[:, 1] != 0.0)]
    assert len(driving) > 10                               # the motor was driven while armed
    off_at = driving[-1, 0]                                # end of the last period with drive
    assert (off_at - last_frame) / F_CPU_HZ <= timeout + 2 * ts + plant.dt
    assert np.all(log[log[:, 0] > off_at, 1] == 0.0)       # and stays off


MARK_ARM, MARK_FAULT_RANGE = 8, 13
RAD_PER_COUNT = 2 * math.pi / COUNTS_PER_REV


@pytest.mark.parametrize("numeric", ["float", "fixed"])
def test_an_inverted_encoder_runs_away_and_the_range_fault_stops_it(numeric):
    """encoder_invert set wrongly: the loop's feedback is positive and the arm runs away; once
    the measured angle leaves the spec's position range (+-pi) the firmware cuts the drive in
    that period and latches fault_range, which refuses ARM until DISARM."""
    from kappa.host import firmware
    from kappa.host.board import BoardRefused

    fw = build_default() if numeric == "float" else firmware.build(numeric="fixed")
    limit = load_spec().ranges["position"].max
    with PinPlant(load_spec()) as plant:
        with open_board(fw, extra_args=plant.harness_args) as board:
            plant.start()
            board.param_set("heartbeat_timeout", 10.0)
            board.param_set("encoder_invert", 1)
            board.arm()
            plant.wait_until(1.0, keepalive=board)
            hello = board.hello()
            with pytest.raises(BoardRefused) as refused:
                board.arm()
            markers = board.transport.board.markers()
        tr = plant.trace()
        log = np.array(plant.duty_log)
    assert not hello.armed and "fault_range" in hello.state_names
    assert refused.value.status == "fault"
    assert "fault bits set: fault_range" in str(refused.value)  # the refusal says which fault
    faults = [c for c, v in markers if v == MARK_FAULT_RANGE]
    assert len(faults) == 1
    before = tr["cycle"] <= faults[0]
    # the fault came with the first encoder counts past the range: the arm was within pi + 3
    # counts until then (a count is played out within one 0.5 ms plant period, the check runs
    # every 2 ms period), and it had run away (x1 > 0 while the measured angle fell)
    assert np.abs(tr["x1"][before]).max() > limit
    assert np.abs(tr["x1"][before]).max() <= limit + 3 * RAD_PER_COUNT
    # no drive from the end of the plant period holding the fault on
    assert np.all(log[log[:, 0] > faults[0] + plant.period_cycles, 1] == 0.0)
    assert np.count_nonzero(log[log[:, 0] <= faults[0], 1]) > 100  # it was driving before


@pytest.mark.parametrize("edges", [1300, 1100])
def test_arm_is_refused_outside_the_position_range(edges):
    """The encoder turned before ARM (quadrature edges 400 cycles apart from power-up; those
    before the firmware's encoder set-up are lost, as on a board turned while it boots): ARM is
    refused with position_out_of_range, no fault latched, exactly when the angle the board
    reports is beyond pi (1300 edges: about 3.33 rad; 1100: about 2.81 rad, taken)."""
    from kappa.host.board import BoardRefused

    limit = load_spec().ranges["position"].max
    with open_board(build_default(), extra_args=("--quadrature", f"400:{edges}")) as board:
        board.param_set("heartbeat_timeout", 10.0)
        seen = [None, board.telemetry(count=1, fresh=True)[0]["y"]]
        while seen[-1] != seen[-2]:  # until the edges are played out
            seen.append(board.telemetry(count=1, fresh=True)[0]["y"])
        y = seen[-1]
        assert y / RAD_PER_COUNT == pytest.approx(round(y / RAD_PER_COUNT), abs=1e-3)
        assert abs(abs(y) - limit) > 0.1  # clearly on one side
        if abs(y) > limit:
            with pytest.raises(BoardRefused) as refusal:
                board.arm()
            assert refusal.value.status == "position_out_of_range"
            assert "outside the spec's position range" in str(refusal.value)
        else:
            board.arm()
        hello = board.hello()
    assert hello.armed is (abs(y) <= limit) and "fault_range" not in hello.state_names
    assert (edges == 1300) is (abs(y) > limit)
