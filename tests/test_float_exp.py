"""kappa_expf (codegen/float_exp.py, codegen/templates/kappa_expf.c.j2): the exp of the generated
setters. Its error against float64 exp, over every float32 the lever arm's setter can pass it and
a sample of the whole range; its C on the host and on the emulated ATmega328P against the numpy
model, bit for bit; and avr-libc's expf, which it replaces, outside the error models' allowance."""

from __future__ import annotations

import ctypes
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen import float_c, float_exp, templating
from codegen.fixed import error_bound
from codegen.host_library import shared_library
from codegen.specs import load_spec
from host import emulator
from fw_support import avr_only

BUILD = Path(__file__).resolve().parents[1] / "build" / "expf-host"
F32 = np.float32

SHIM = """\
#include <stdint.h>
[[ helper ]]
void kappa_expf_n(const float *x, float *y, int n)
{
    for (int k = 0; k < n; k++)
        y[k] = kappa_expf(x[k]);
}
"""


def helper_source() -> str:
    return templating.environment().get_template("kappa_expf.c.j2").render(**float_exp.template_context())


def special_arguments() -> np.ndarray:
    """The thresholds and their neighbours, zeros, infinities, NaN, n = 128, ties of n."""
    points = [0.0, -0.0, 1.0, -1.0, float_exp.X_MIN, float_exp.X_MAX, 88.0, 88.38, 88.72284, -87.0,
              -87.33001, 1e-30, -1e-30, np.inf, -np.inf, np.nan, 1e10, -1e10]
    points += [(k + 0.5) * np.log(2.0) for k in range(-126, 128)]   # x log2(e) near half an integer
    x = np.array(points, dtype=F32)
    return np.concatenate([x, np.nextafter(x, F32(np.inf)), np.nextafter(x, F32(-np.inf))])


def random_arguments(n: int, seed: int) -> np.ndarray:
    """Uniform over the range, log-uniform over [1e-8, 88] in magnitude, and the setter's [-4, 0]."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(float_exp.X_MIN - 2, float_exp.X_MAX + 2, n)
    b = np.exp(rng.uniform(np.log(1e-8), np.log(88.0), n)) * rng.choice([-1.0, 1.0], n)
    c = rng.uniform(-4.0, 0.0, n)
    return np.concatenate([a, b, c]).astype(F32)


def same_bits(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Equal as float32 bit patterns (any NaN equals any NaN)."""
    return (a.view(np.uint32) == b.view(np.uint32)) | (np.isnan(a) & np.isnan(b))


def setter_domain(spec) -> tuple[float, float]:
    """-Ts / eps over the tunable box: what the "current" ESO's setter passes to exp."""
    ts, eps = spec.tunable("sample_time"), spec.tunable("observer_eps")
    return -ts.max / eps.min, -ts.min / eps.max


def test_error_over_every_argument_of_the_lever_arms_setter():
    """Exhaustive over [-4, -0.002] (9.2e7 floats): within ERROR_UNITS, inside the 4 UNIT the
    float and fixed error models allow a library function (measured 1.22)."""
    lo, hi = setter_domain(load_spec())
    worst, where, count = float_exp.max_error_units(lo, hi)
    assert count > 9e7
    assert worst <= float_exp.ERROR_UNITS, where
    assert float_exp.ERROR_UNITS < min(float_c.LIBM_ULPS, error_bound.LIBM_ULPS)


def test_error_over_a_sample_of_the_whole_range():
    """Every 101st float32 of [X_MIN, X_MAX] (2.2e7; the whole range takes 3 minutes with
    `python -m codegen.float_exp`: 1.37 UNIT), and within one ulp of float64 exp."""
    worst, where, count = float_exp.max_error_units(stride=101)
    assert count > 2e7 and worst <= float_exp.ERROR_UNITS, where
    x = random_arguments(100_000, seed=3)
    x = x[(x >= F32(float_exp.X_MIN)) & (x <= F32(float_exp.X_MAX))]
    exact = np.exp(x.astype(np.float64))
    assert np.all(np.abs(float_exp.expf_model(x) - exact) <= np.spacing(exact.astype(F32)))


def test_edges():
    y = float_exp.expf_model(np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 89.0, -88.0, float_exp.X_MAX,
                                       float_exp.X_MIN], dtype=F32))
    assert y[0] == 1.0 and y[1] == 1.0 and np.isnan(y[2])
    assert y[3] == np.inf and y[4] == 0.0 and y[5] == np.inf and y[6] == 0.0
    assert np.isfinite(y[7]) and y[7] > 3.4e38                     # the largest finite result
    assert y[8] >= np.finfo(F32).tiny                              # the smallest is normal


@pytest.fixture(scope="module")
def host_expf():
    files = {"expf.c": templating.environment().from_string(SHIM).render(helper=helper_source())}
    lib = ctypes.CDLL(str(shared_library(files, ["expf.c"], BUILD, "expf", "libexpf.so")))
    f32 = np.ctypeslib.ndpointer(np.float32)
    lib.kappa_expf_n.argtypes = [f32, f32, ctypes.c_int]

    def run(x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float32)
        y = np.zeros_like(x)
        lib.kappa_expf_n(x, y, len(x))
        return y
    return run


def test_host_c_equals_the_model_bit_for_bit(host_expf):
    x = np.concatenate([special_arguments(), random_arguments(300_000, seed=1),
                        np.concatenate(list(float_exp.floats_between(-100.0, 100.0, stride=997)))])
    mismatch = ~same_bits(host_expf(x), float_exp.expf_model(x))
    assert not mismatch.any(), x[mismatch][:10]


AVR_DRIVER = """\
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <stdint.h>
#include <math.h>
[[ helper ]]
static const uint32_t X[[ '[' ]][[ n ]]] PROGMEM = {[[ bits ]]};

static void put(float y)
{
    union { float f; uint32_t u; } b;
    b.f = y;
    GPIOR1 = (uint8_t)b.u; GPIOR1 = (uint8_t)(b.u >> 8); GPIOR1 = (uint8_t)(b.u >> 16); GPIOR1 = (uint8_t)(b.u >> 24);
}

int main(void)
{
    for (uint16_t k = 0; k < [[ n ]]; k++) {
        union { float f; uint32_t u; } x;
        x.u = pgm_read_dword(&X[k]);
        put(kappa_expf(x.f));
        put(expf(x.f));   /* avr-libc's, for comparison */
    }
    GPIOR0 = 9;
    for (;;) {}
}
"""


@pytest.fixture(scope="module")
def avr_results(tmp_path_factory):
    x = np.concatenate([special_arguments(), random_arguments(500, seed=2)])
    source = templating.environment().from_string(AVR_DRIVER).render(
        helper=helper_source(), n=len(x), bits=", ".join(f"0x{b:08X}UL" for b in x.view(np.uint32)))
    work = tmp_path_factory.mktemp("expf_avr")
    (work / "expf_check.c").write_text(source)
    cmd = ["avr-gcc", "-mmcu=atmega328p", "-Os", "-std=gnu99", "-Wall", "-Wextra", "-Werror",
           str(work / "expf_check.c"), "-lm", "-o", str(work / "expf_check.elf")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = emulator.run_cycles(work / "expf_check.elf", max_cycles=200_000_000, timeout_s=120.0, exit_on_marker=9)
    raw = bytes(v for _, v, reg in run.data if reg == 1)
    y = np.array(struct.unpack(f"<{len(raw) // 4}I", raw), dtype=np.uint32).view(F32)
    return x, y[0::2], y[1::2]


@pytest.mark.avr
@avr_only
def test_avr_equals_the_model_bit_for_bit(avr_results):
    """The same bits on the AVR (avr-gcc's soft float) as on the host: PIL = SIL at any tunables."""
    x, ours, _ = avr_results
    assert len(ours) == len(x) > 2000
    mismatch = ~same_bits(ours, float_exp.expf_model(x))
    assert not mismatch.any(), x[mismatch][:10]


@pytest.mark.avr
@avr_only
def test_avr_libc_expf_is_outside_the_library_allowance(avr_results):
    """Why kappa_expf exists: on the setter's domain avr-libc's expf is off by more than the
    4 UNIT the error models allow (measured 6.4 UNIT on 3000 arguments) and often differs
    from the host's correctly rounded result."""
    x, _, libc = avr_results
    keep = (x >= -4.0) & (x <= 0.0)
    exact = np.exp(x[keep].astype(np.float64))
    units = np.abs(libc[keep] - exact) / (exact * 2.0**-24)
    differ = np.count_nonzero(libc[keep] != exact.astype(F32))
    print(f"avr-libc expf on [-4, 0]: up to {units.max():.2f} UNIT, {differ} of {keep.sum()} not correctly rounded")
    assert units.max() > float_c.LIBM_ULPS
    assert differ > 0.1 * keep.sum()
