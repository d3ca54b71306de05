"""Full-peripheral loop: the real firmware drives the lever arm through the emulated board's
pins (H-bridge PWM and direction out, quadrature encoder in), the plant on the host in lockstep
(host/pins.py, firmware/emulator/plant_link.c)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from codegen.specs import load_spec
from host.emulator import F_CPU_HZ
from host.pins import PinPlant
from host.sil import SilController
from sim.plant import PlantModel
from sim.references import make_reference
from sim.sensors import Encoder, SensorSuite
from sim.simulate import simulate
from fw_support import build_default, needs_avr, open_board

pytestmark = needs_avr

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
