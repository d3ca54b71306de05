"""The firmware's DC-motor inversion (firmware/src/motor.c), compiled for the host: the PWM
counts for a torque and an arm rate against the motor equations written out independently,
V duty = R i + kt g w (back EMF compensated), torque = g kt i."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from support import REPO
from kappa.codegen.host_library import shared_library

SRC = REPO / "firmware" / "src"
BUILD = REPO / "build" / "motor-host"
FULL_SCALE = 799  # HAL_PWM_PERIOD - 1 at 20 kHz

SHIM = r"""
#include "motor.h"
void motor_counts(float kt, float r, float v, float g, uint8_t backemf, int16_t fs, int n,
                  const float *torque, const float *rate, int16_t *out)
{
    motor_model_t m;
    motor_configure(&m, kt, r, v, g, backemf, fs);
    for (int k = 0; k < n; k++)
        out[k] = motor_duty(&m, torque[k], rate[k]);
}
"""


@pytest.fixture(scope="module")
def counts():
    files = {n: (SRC / n).read_text() for n in ("motor.c", "motor.h", "float_bits.h")}
    files["shim.c"] = SHIM
    lib = ctypes.CDLL(str(shared_library(files, ["motor.c", "shim.c"], BUILD, "motor", "libmotor.so")))
    f32 = np.ctypeslib.ndpointer(np.float32)
    lib.motor_counts.argtypes = [ctypes.c_float] * 4 + [ctypes.c_uint8, ctypes.c_int16, ctypes.c_int, f32, f32,
                                                         np.ctypeslib.ndpointer(np.int16)]

    def run(kt, r, v, g, backemf, torque, rate):
        torque, rate = np.ascontiguousarray(torque, np.float32), np.ascontiguousarray(rate, np.float32)
        out = np.zeros(len(torque), np.int16)
        lib.motor_counts(kt, r, v, g, backemf, FULL_SCALE, len(torque), torque, rate, out)
        return out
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
    exact = model_duty(kt, r, v, g, backemf, np.float32(torque), np.float32(rate)) * FULL_SCALE
    want = np.where(exact >= 0, np.floor(exact + 0.5), -np.floor(-exact + 0.5)).astype(int)
    near_half = np.abs(np.abs(exact - np.trunc(exact)) - 0.5) < 1e-3
    assert np.all(np.abs(got - want) <= 1)
    assert np.array_equal(got[~near_half], want[~near_half])
    assert got.max() == FULL_SCALE and got.min() == -FULL_SCALE  # the range holds saturated duties


def test_no_drive_for_a_non_finite_torque_or_rate(counts):
    bad = [np.nan, np.inf, -np.inf]
    got = counts(0.1, 2.0, 12.0, 5.0, 1, bad + [0.5] * 3, [0.0] * 3 + bad)
    assert np.all(got == 0)
