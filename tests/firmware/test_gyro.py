"""The gyro path of the firmware: the real firmware reads the MPU-6050 model of the emulated
board (firmware/emulator/mpu6050.c) over TWI, the arm's rate coming from the host plant in
lockstep (host/pins.py). What is checked: the reading reaches the telemetry bit for bit, a law
that uses the rate tracks with it, and losing the sensor is reported, and turns the motor off
when the law needs it."""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
import pytest

from kappa.codegen import protocol
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.specs import load_spec
from kappa.host import firmware
from kappa.host.board import BoardRefused
from kappa.host.emulator import F_CPU_HZ
from kappa.host.pins import PinPlant
from kappa.host.sil import SilController
from kappa.sim.plant import PlantModel
from kappa.sim.references import make_reference
from kappa.sim.sensors import Encoder, Gyro, SensorSuite
from kappa.sim.simulate import simulate
from support.firmware import build_default, open_board

pytestmark = pytest.mark.avr

COUNTS_PER_REV = 4 * 600                     # the board's default encoder, x4 decoding
LSB_PER_RAD_S = 131.0 * 180.0 / math.pi      # MPU-6050 at +-250 deg/s (FS_SEL 0), datasheet
#: the firmware's conversion, in float32 as gyro.c does it: raw * (0.017453292f / 131.0f)
FIRMWARE_RAD_PER_LSB = np.float32(np.float32(0.017453292) / np.float32(131.0))
FAULT_GYRO = protocol.STATE.value("fault_gyro")
ARMED = protocol.STATE.value("armed")
MARK_DISARM, MARK_ARM, MARK_FAULT_GYRO = 5, 8, 10   # firmware/src/hal_system.h


@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.fixture(scope="module")
def fw_gyro_law():
    return firmware.build(options=ControllerOptions(velocity_source="gyro"))


@contextmanager
def armed_on_the_pins(fw, gyro: bool, extra_args: tuple[str, ...] = ()):
    """(plant, board): the firmware of `fw` driving the lever arm through the pins, the gyro read
    every period (gyro_enable), the periodic path (both signs of rate), armed."""
    with PinPlant(load_spec(), gyro=gyro) as plant:
        with open_board(fw, extra_args=plant.harness_args + extra_args) as board:
            plant.start()
            board.param_set("heartbeat_timeout", 10.0)
            board.param_set("gyro_enable", 1)
            board.param_set("reference_mode", 2)          # = sim.references.PeriodicMultiSine()
            board.arm()
            yield plant, board


def served_raw(plant: PinPlant) -> np.ndarray:
    """What the MPU-6050 model put in GYRO_ZOUT each plant period, computed here from the
    plant's rate (0 until the release): the datasheet's scale, rounded, saturated to int16."""
    rest = len(plant.duty_log) - len(plant.rows)
    raw = np.round(plant.trace()["x2"] * LSB_PER_RAD_S)
    return np.concatenate([np.zeros(rest), np.clip(raw, -32768, 32767)])


def served_index(readings: np.ndarray, t_ms: np.ndarray, served: np.ndarray, per_ms: int) -> int:
    """The offset a with each reading equal to served[a + per_ms * t_ms + j], j in {-1, 0, 1}
    (the read's phase in the plant period moves by the interrupts before it), for all readings;
    asserts that one exists."""
    want = np.float32(served) * FIRMWARE_RAD_PER_LSB
    base = per_ms * t_ms.astype(int)
    for a in range(-per_ms * int(t_ms.min()), len(served) - int(base.max()) - 1):
        k = a + base
        if k.min() < 1:
            continue
        if np.all((want[k - 1] == readings) | (want[k] == readings) | (want[k + 1] == readings)):
            return a
    raise AssertionError("no time offset maps the telemetry's gyro readings onto what the sensor served")


def test_gyro_reading_reaches_the_telemetry_bit_for_bit(fw):
    """Every telemetry gyro value is float32(raw * 0.017453292f / 131) for the GYRO_ZOUT the model
    served at that record's time (one offset for the whole run, give or take a plant period): so
    the wake-up and scale writes, the register address (z axis), the byte order, the sign and the
    timing are all right."""
    with armed_on_the_pins(fw, gyro=True) as (plant, board):
        rows = board.telemetry(count=400, keepalive=True, fresh=True)
        board.disarm()
    served = served_raw(plant)
    rows = [r for r in rows if r["state"] & ARMED]
    gyro = np.array([r["gyro"] for r in rows], dtype=np.float32)
    assert len(rows) > 300 and not any(r["state"] & FAULT_GYRO for r in rows)
    raw = gyro / FIRMWARE_RAD_PER_LSB
    assert raw.max() > 1000 and raw.min() < -1000, "the path must drive the rate both ways"
    t_ms = np.array([r["t_ms"] for r in rows])
    per_ms = round(F_CPU_HZ / 1000 / plant.period_cycles)
    served_index(gyro, t_ms, served, per_ms)
    # the check can fail: readings of the wrong sign or at another full scale match no offset
    for wrong in (-gyro, np.float32(2) * gyro):
        with pytest.raises(AssertionError):
            served_index(wrong, t_ms, served, per_ms)


def test_missing_gyro_is_reported_and_the_observer_law_runs_on(fw):
    """No device at 0x68: the state says fault_gyro, the rate reads 0, and the default law (its
    velocity from the ESO) stays armed and keeps driving."""
    with armed_on_the_pins(fw, gyro=False) as (_, board):
        rows = board.telemetry(count=200, keepalive=True, fresh=True)
        board.disarm()
    assert all(r["state"] & FAULT_GYRO for r in rows)
    assert all(r["gyro"] == 0.0 for r in rows)
    armed = [r for r in rows if r["state"] & ARMED]
    assert len(armed) >= 150 and max(abs(r["u"]) for r in armed) > 0.01


def test_gyro_law_tracks_with_the_emulated_gyro_within_twice_sil(fw_gyro_law):
    """The law with velocity_source="gyro" closes the loop through the pins and the TWI bus,
    against the SIL of the same law with the same encoder and an exact rate each period."""
    duration = 10.0
    spec = load_spec()
    reference = make_reference("periodic")
    sil = simulate(SilController(spec, options=ControllerOptions(velocity_source="gyro")), PlantModel(spec),
                   reference, duration, SensorSuite(Encoder(2 * math.pi / COUNTS_PER_REV), Gyro(rate_hz=None)))
    rms_sil = float(np.sqrt(np.mean((sil.x1 - sil.r) ** 2)))
    with armed_on_the_pins(fw_gyro_law, gyro=True) as (plant, board):
        plant.wait_until(duration, keepalive=board)
        board.disarm()
        counters = board.counters()
    rms_pins = plant.tracking_rms(reference, duration)
    print(f"gyro law: full-peripheral RMS {rms_pins:.5f} rad, SIL {rms_sil:.5f} rad")
    assert rms_pins <= 2 * rms_sil, (rms_pins, rms_sil)
    assert counters["overruns"] == 0 and not counters["state"] & FAULT_GYRO


def test_gyro_law_refuses_to_arm_without_a_gyro(fw_gyro_law):
    spec = load_spec()
    with PinPlant(spec, gyro=False) as plant:
        with open_board(fw_gyro_law, extra_args=plant.harness_args) as board:
            plant.start()
            with pytest.raises(BoardRefused) as off:
                board.arm()                               # gyro_enable is 0 by default
            board.param_set("gyro_enable", 1)
            with pytest.raises(BoardRefused) as absent:
                board.arm()                               # enabled, but nothing answers
            assert board.hello().state & FAULT_GYRO
            assert plant.released_at is None              # the motor was never driven
    assert off.value.status == absent.value.status == "no_gyro"


def test_gyro_law_turns_the_motor_off_when_the_gyro_is_lost(fw_gyro_law):
    """The sensor stops answering at 1.5 s of emulated time while the gyro law runs: the next
    period disarms with a latched fault_gyro, the pins stop driving, ARM is refused until DISARM
    clears the fault, and then still refused while the sensor is gone."""
    unplug = int(1.5 * F_CPU_HZ)
    with armed_on_the_pins(fw_gyro_law, gyro=True, extra_args=("--mpu6050-unplug", str(unplug))) as (plant, board):
        emulated = board.transport.board
        plant.wait_until(1.6, keepalive=board)            # plant time starts after boot: past the unplug
        state = board.hello().state
        with pytest.raises(BoardRefused) as latched:
            board.arm()
        board.disarm()                                    # clears the latched fault
        with pytest.raises(BoardRefused) as gone:
            board.arm()
        markers = emulated.markers()
    log = np.array(plant.duty_log)
    armed_at = next(c for c, v in markers if v == MARK_ARM)
    assert armed_at < unplug
    fault = [c for c, v in markers if v == MARK_FAULT_GYRO]
    assert len(fault) == 1
    ts = 0.002
    assert unplug < fault[0] <= unplug + ts * F_CPU_HZ + 20000     # one period, plus the TWI reads
    disarm = next(c for c, v in markers if v == MARK_DISARM and c >= fault[0] - 2000)
    assert disarm <= fault[0]
    assert np.any(log[(log[:, 0] > armed_at) & (log[:, 0] < unplug), 1] != 0.0)   # it was driving
    assert np.all(log[log[:, 0] > disarm + plant.period_cycles, 1] == 0.0)          # and stopped
    assert state & FAULT_GYRO and not state & ARMED
    assert latched.value.status == "fault" and gone.value.status == "no_gyro"
