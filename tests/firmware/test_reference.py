"""The firmware's on-board reference generator (firmware/src/reference.c): its samples against
sim.references, its quarter-wave table against codegen.sine_table, and its cost: with the
periodic path the firmware keeps up with the fastest sample time the spec allows."""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest

from support import REPO
from kappa.codegen import sine_table
from kappa.codegen.host_library import shared_library
from kappa.codegen.specs import load_spec
from kappa.host.bench_report import period_benchmark
from kappa.sim.references import Harmonic, PeriodicMultiSine


SRC = REPO / "firmware" / "src"
BUILD = REPO / "build" / "reference-host"
#: interpolation h^2 / 8 with h = 2 pi / 512, plus the Q29 entries' and products' truncation
SINE_ERROR = (2 * math.pi / (4 * sine_table.STEPS)) ** 2 / 8 + 2.0**-21
F32 = 2.0**-24
STEP, HARMONIC, PERIODIC = 0, 1, 2   # reference_mode (firmware/src/reference.h)

SHIM = r"""
#include "reference.h"
/* n samples of the generator after configure + start: out = r0 rd0 rdd0 r1 ... */
void reference_samples(uint8_t mode, float amplitude, float frequency, float ts, int n, float *out,
                       uint32_t *steps)
{
    reference_t g = { 0 };
    reference_configure(&g, mode, amplitude, frequency, ts);
    reference_start(&g);
    steps[0] = g.step[0];
    steps[1] = g.step[1];
    for (int k = 0; k < n; k++) {
        reference_sample_t s;
        reference_next(&g, &s);
        out[3 * k] = s.r;
        out[3 * k + 1] = s.rd;
        out[3 * k + 2] = s.rdd;
    }
}
"""


@pytest.fixture(scope="module")
def generator():
    files = {n: (SRC / n).read_text() for n in ("reference.c", "reference.h", "sine_table.h", "hal_flash.h")}
    files["shim.c"] = SHIM
    lib = ctypes.CDLL(str(shared_library(files, ["reference.c", "shim.c"], BUILD, "reference", "libref.so")))
    lib.reference_samples.argtypes = [ctypes.c_uint8, ctypes.c_float, ctypes.c_float, ctypes.c_float, ctypes.c_int,
                                      np.ctypeslib.ndpointer(np.float32), np.ctypeslib.ndpointer(np.uint32)]

    def run(mode: int, amplitude: float, frequency: float, ts: float, n: int):
        out, steps = np.zeros(3 * n, np.float32), np.zeros(2, np.uint32)
        lib.reference_samples(mode, amplitude, frequency, ts, n, out, steps)
        return out.reshape(n, 3).astype(float), steps
    return run


def test_committed_sine_table_is_up_to_date():
    assert (SRC / "sine_table.h").read_text() == sine_table.render()


def test_sine_table_entries_are_the_nearest_q29():
    q = np.array(sine_table.entries(), dtype=float)
    exact = np.sin(np.arange(sine_table.STEPS + 1) * math.pi / (2 * sine_table.STEPS)) * 2.0**29
    assert np.abs(q - exact).max() <= 0.5 and q[-1] == 2**29
    assert np.diff(q).max() < 2**23                 # so that (b - a) >> 8 fits the firmware's int16


@pytest.mark.parametrize("mode", [HARMONIC, PERIODIC])
@pytest.mark.parametrize("amplitude, frequency, ts", [(1.0, 0.2, 0.002), (-3.0, 5.0, 0.001), (0.7, 3.3, 0.02)])
def test_sines_against_the_exact_ones_at_the_generators_frequency(generator, mode, amplitude, frequency, ts):
    """r, r', r'' of every sample against float64 sines at the phases the generator steps
    through; its frequency against f ts, to float32 rounding."""
    n = 20000
    got, steps = generator(mode, amplitude, frequency, ts, n)
    f32 = float(np.float32(frequency)) * float(np.float32(ts))
    ratios = (1.0, 2.5) if mode == PERIODIC else (1.0,)
    weights = (0.5, 0.25) if mode == PERIODIC else (1.0,)
    want = np.zeros((n, 3))
    tol = np.zeros(3)
    k = np.arange(n, dtype=np.uint64)
    for i, (ratio, weight) in enumerate(zip(ratios, weights)):
        cycles = ratio * f32
        assert abs(steps[i] * 2.0**-32 - cycles) <= 2 * F32 * cycles + 2.0**-32
        phase = (k * np.uint64(steps[i]) % np.uint64(2**32)).astype(float) * 2.0**-32 * 2 * math.pi
        a, w = amplitude * weight, 2 * math.pi * frequency * ratio
        want += np.stack([a * np.sin(phase), a * w * np.cos(phase), -a * w * w * np.sin(phase)], axis=1)
        tol += np.abs([a, a * w, a * w * w]) * (SINE_ERROR + 8 * F32)
    err = np.abs(got - want).max(axis=0)
    assert np.all(err <= tol), (err, tol)


def test_periodic_path_matches_sim_references(generator):
    """The board's default periodic path against sim.references over 10 s at 500 Hz: the
    interpolation bound plus the frequency's float32 rounding over the run."""
    ts, n = 0.002, 5000
    got, _ = generator(PERIODIC, 1.0, 0.2, ts, n)
    t = np.arange(n) * ts
    want = np.stack(PeriodicMultiSine().evaluate(t), axis=1)
    drift = 2 * math.pi * 0.5 * t[-1] * 3 * F32                 # phase error of the faster sine [rad]
    w = 2 * math.pi * np.array([0.2, 0.5])
    scale = np.array([0.75, 0.5 * w[0] + 0.25 * w[1], 0.5 * w[0] ** 2 + 0.25 * w[1] ** 2])
    err = np.abs(got - want).max(axis=0)
    assert np.all(err <= scale * (SINE_ERROR + 8 * F32 + drift)), err


def test_harmonic_and_step_modes(generator):
    got, _ = generator(HARMONIC, 0.5, 1.0, 0.001, 2000)
    t = np.arange(2000) * 0.001
    want = np.stack(Harmonic(0.5, 1.0).evaluate(t), axis=1)
    assert np.abs(got - want).max() <= 0.5 * (2 * math.pi) ** 2 * (SINE_ERROR + 8 * F32 + 1e-6)
    got, _ = generator(STEP, -1.25, 1.0, 0.001, 10)
    assert np.all(got == [[-1.25, 0.0, 0.0]] * 10)


@pytest.mark.avr
@pytest.mark.parametrize("numeric", ["float", "fixed"])
def test_no_overrun_at_1_khz_with_the_periodic_path_telemetry_and_the_gyro(numeric):
    """The heaviest configuration at the fastest sample time the spec allows (0.001 s): the
    periodic path, telemetry at 100 Hz and the gyro read every period (kappa bench's
    period_benchmark). With avr-libc's sinf and cosf the reference alone took 11500 cycles of
    the 16000 and every other period was missed."""
    spec = load_spec()
    assert spec.tunable("sample_time").min == 0.001
    got = period_benchmark(spec, numeric)
    assert got["period_cycles_available"] == 16000
    assert got[f"{numeric}_period_steps"] >= 1900          # armed: 2 s of periods with a step each
    assert got[f"{numeric}_period_overruns"] == 0 and got[f"{numeric}_period_tx_dropped"] == 0
    # the firmware's own count of its longest period is the emulator's, to the cycle; and a
    # fifth of the period is left, for the real 400 kHz bus (simavr's TWI takes 1 us a bit
    # time, the chip 2.5 us: some 1500 cycles more for the gyro's read)
    assert got[f"{numeric}_period_cycles_max_counted"] == got[f"{numeric}_period_cycles_max"] < 16000 * 0.8
    # time asleep (the harness's count) is part of what the ticks leave: the main loop and the
    # other interrupts take the rest; the longest period left less asleep than the average
    idle = got[f"{numeric}_period_idle_fraction"]
    assert 0 <= got[f"{numeric}_period_idle_fraction_min"] <= idle < got[f"{numeric}_period_idle_fraction_ticks"]
