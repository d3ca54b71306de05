"""The firmware's DC-motor inversion (firmware/src/motor.c), compiled for the host: the PWM
counts for a torque and an arm rate against the motor equations written out independently,
V duty = R i + kt g w (back EMF compensated), torque = g kt i; its achievable torque range and
delivered torque; and sim.motor, the host's copy of the same model, against it."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from support import REPO
from kappa.codegen.host_library import shared_library

SRC = REPO / "firmware" / "src"
BUILD = REPO / "build" / "motor-host"
PER_DUTY = 800    # HAL_PWM_PERIOD at 20 kHz: counts for duty 1 (OCR1A / (ICR1 + 1))
FULL_SCALE = 799  # HAL_PWM_PERIOD - 1: the largest OCR1A, the duty limit

SHIM = r"""
#include "motor.h"
void motor_counts(float kt, float r, float v, float g, uint8_t backemf, int16_t per_duty, int16_t fs, int n,
                  const float *torque, const float *rate, int16_t *out, uint8_t *clipped)
{
    motor_model_t m;
    motor_configure(&m, kt, r, v, g, backemf, per_duty, fs);
    for (int k = 0; k < n; k++)
        out[k] = motor_duty(&m, torque[k], rate[k], &clipped[k]);
}
void motor_ranges(float kt, float r, float v, float g, uint8_t backemf, int16_t per_duty, int16_t fs, int n,
                  const float *rate, float *lo, float *hi, const int16_t *counts, float *delivered)
{
    motor_model_t m;
    motor_configure(&m, kt, r, v, g, backemf, per_duty, fs);
    for (int k = 0; k < n; k++) {
        motor_torque_range(&m, rate[k], &lo[k], &hi[k]);
        delivered[k] = motor_delivered(&m, counts[k], rate[k]);
    }
}
"""


@pytest.fixture(scope="module")
def counts():
    files = {n: (SRC / n).read_text() for n in ("motor.c", "motor.h", "float_bits.h")}
    files["shim.c"] = SHIM
    lib = ctypes.CDLL(str(shared_library(files, ["motor.c", "shim.c"], BUILD, "motor", "libmotor.so")))
    f32 = np.ctypeslib.ndpointer(np.float32)
    i16 = np.ctypeslib.ndpointer(np.int16)
    head = [ctypes.c_float] * 4 + [ctypes.c_uint8, ctypes.c_int16, ctypes.c_int16, ctypes.c_int]
    lib.motor_counts.argtypes = head + [f32, f32, i16, np.ctypeslib.ndpointer(np.uint8)]
    lib.motor_ranges.argtypes = head + [f32, f32, f32, i16, f32]

    def run(kt, r, v, g, backemf, torque, rate, with_clipped=False):
        torque, rate = np.ascontiguousarray(torque, np.float32), np.ascontiguousarray(rate, np.float32)
        out = np.zeros(len(torque), np.int16)
        clipped = np.zeros(len(torque), np.uint8)
        lib.motor_counts(kt, r, v, g, backemf, PER_DUTY, FULL_SCALE, len(torque), torque, rate, out, clipped)
        return (out, clipped) if with_clipped else out

    def ranges(kt, r, v, g, backemf, rate, counts_):
        rate = np.ascontiguousarray(rate, np.float32)
        counts_ = np.ascontiguousarray(counts_, np.int16)
        lo, hi, delivered = (np.zeros(len(rate), np.float32) for _ in range(3))
        lib.motor_ranges(kt, r, v, g, backemf, PER_DUTY, FULL_SCALE, len(rate), rate, lo, hi, counts_, delivered)
        return lo, hi, delivered
    run.ranges = ranges
    return run


def model_duty(kt, r, v, g, backemf, torque, rate):
    """The duty in [-1, 1] that drives `torque` [N m] at `rate` [rad/s], in float64."""
    current = np.asarray(torque, float) / (g * kt)
    volts = r * current + (kt * g * np.asarray(rate, float) if backemf else 0.0)
    return np.clip(volts / v, -1.0, 1.0)


@pytest.mark.parametrize("kt, r, v, g, backemf", [(0.1, 2.0, 12.0, 5.0, 1), (0.1, 2.0, 12.0, 5.0, 0),
                                                  (0.03, 0.8, 24.0, 30.0, 1), (1.0, 10.0, 6.0, 1.0, 1)])
def test_counts_invert_the_motor_equations(counts, kt, r, v, g, backemf):
    """Within one count where the exact duty x full scale lies within float32 rounding (1e-3
    counts here) of a half count, exact elsewhere; saturated at full scale both ways."""
    rng = np.random.default_rng(11)
    torque = rng.uniform(-3, 3, 50_000)
    rate = rng.uniform(-30, 30, 50_000)
    got = counts(kt, r, v, g, backemf, torque, rate).astype(int)
    exact = np.clip(model_duty(kt, r, v, g, backemf, np.float32(torque), np.float32(rate)) * PER_DUTY,
                    -FULL_SCALE, FULL_SCALE)
    want = np.where(exact >= 0, np.floor(exact + 0.5), -np.floor(-exact + 0.5)).astype(int)
    near_half = np.abs(np.abs(exact - np.trunc(exact)) - 0.5) < 1e-3
    assert np.all(np.abs(got - want) <= 1)
    assert np.array_equal(got[~near_half], want[~near_half])
    assert got.max() == FULL_SCALE and got.min() == -FULL_SCALE  # the range holds saturated duties


def test_no_drive_for_a_non_finite_torque_or_rate(counts):
    bad = [np.nan, np.inf, -np.inf]
    got = counts(0.1, 2.0, 12.0, 5.0, 1, bad + [0.5] * 3, [0.0] * 3 + bad)
    assert np.all(got == 0)


MOTORS = [(0.1, 2.0, 12.0, 5.0, 1), (0.1, 2.0, 3.0, 5.0, 1), (0.1, 2.0, 12.0, 5.0, 0), (0.03, 0.8, 24.0, 30.0, 1)]


def _motor(kt, r, v, g, backemf):
    from kappa.sim.motor import DCMotor

    return DCMotor(torque_constant=kt, resistance=r, supply_voltage=v, gear_ratio=g, backemf=bool(backemf))


@pytest.mark.parametrize("kt, r, v, g, backemf", MOTORS)
def test_the_host_model_computes_the_boards_counts(counts, kt, r, v, g, backemf):
    """sim.motor.duty_counts_clipped (what sim, SIL and PIL put on the plant) gives motor.c's counts
    and clip flags bit for bit: the same float32 operations in the same order."""
    from kappa.sim.motor import duty_counts_clipped

    rng = np.random.default_rng(5)
    torque = np.float32(rng.uniform(-4, 4, 3000))
    rate = np.float32(rng.uniform(-40, 40, 3000))
    got, clipped = counts(kt, r, v, g, backemf, torque, rate, with_clipped=True)
    m = _motor(kt, r, v, g, backemf)
    host = [duty_counts_clipped(m, float(t), float(w)) for t, w in zip(torque, rate)]
    assert [c for c, _ in host] == got.tolist()
    assert [int(c) for _, c in host] == clipped.tolist()
    assert 0 < clipped.sum() < len(clipped)       # both cases occur


@pytest.mark.parametrize("kt, r, v, g, backemf", MOTORS)
def test_achievable_range_and_delivered_torque(counts, kt, r, v, g, backemf):
    """motor_torque_range: at its bounds the duty is the limit (+-799 counts) and nothing is clipped,
    beyond them (1 %) the duty is clipped; the bounds are the motor equations' torque at duty
    +-799/800 with the back-EMF the board compensates (relative 1e-5: float32). motor_delivered is
    g kt (duty v - kt g w) / r for the counts sent (with or without compensation: the back-EMF acts)."""
    rng = np.random.default_rng(8)
    rate = np.float32(rng.uniform(-30, 30, 2000))
    sent = rng.integers(-FULL_SCALE, FULL_SCALE + 1, 2000).astype(np.int16)
    lo, hi, delivered = counts.ranges(kt, r, v, g, backemf, rate, sent)
    k, emf = g * kt / r, (kt * g * rate.astype(float) if backemf else 0.0)
    duty_limit = FULL_SCALE / PER_DUTY
    np.testing.assert_allclose(hi, k * (duty_limit * v - emf), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(lo, k * (-duty_limit * v - emf), rtol=1e-5, atol=1e-6)
    at_hi, c_hi = counts(kt, r, v, g, backemf, hi, rate, with_clipped=True)
    at_lo, c_lo = counts(kt, r, v, g, backemf, lo, rate, with_clipped=True)
    assert np.all(at_hi == FULL_SCALE) and np.all(at_lo == -FULL_SCALE)
    assert not c_hi.any() and not c_lo.any()
    width = hi - lo
    _, beyond = counts(kt, r, v, g, backemf, hi + 0.01 * width, rate, with_clipped=True)
    assert beyond.all()
    np.testing.assert_allclose(delivered, k * (sent / PER_DUTY * v - kt * g * rate.astype(float)), rtol=1e-5, atol=1e-5)
    m = _motor(kt, r, v, g, backemf)
    np.testing.assert_allclose([m.torque_range(float(w)) for w in rate], np.stack([lo, hi], 1), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose([m.delivered(int(c), float(w)) for c, w in zip(sent, rate)], delivered, rtol=1e-5, atol=1e-5)
