"""kappa_expf, kappa_sinf, kappa_cosf, kappa_tanhf (codegen/float_functions.py,
codegen/templates/kappa_functions.c.j2): their error against float64 over their ranges (exp
exhaustively over every argument the lever arm's setter can pass it); their C on the host and on
the emulated ATmega328P against the numpy models, bit for bit; and avr-libc's functions, which
they replace, measured against the same yardstick."""

from __future__ import annotations

import ctypes
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen import float_c, float_functions as ff, templating
from codegen.fixed import error_bound
from codegen.host_library import shared_library
from codegen.specs import load_spec
from host import emulator
from fw_support import avr_only

BUILD = Path(__file__).resolve().parents[1] / "build" / "float-functions-host"
F32 = np.float32
KINDS = ("exp", "sin", "cos", "tanh")
ALL = [ff.HELPERS[k] for k in KINDS]


def functions_source() -> str:
    return templating.environment().get_template("kappa_functions.c.j2").render(**ff.template_context(ALL))


def special_arguments() -> np.ndarray:
    """Thresholds and their neighbours, zeros, infinities, NaN, ties of the reductions."""
    points = [0.0, -0.0, 1.0, -1.0, ff.EXP_X_MIN, ff.EXP_X_MAX, 88.38, 88.72284, -87.33001, 1e-30, -1e-30,
              np.inf, -np.inf, np.nan, 1e10, -1e10, ff.TRIG_X_MAX, -ff.TRIG_X_MAX, ff.TANH_SMALL, ff.TANH_ONE,
              np.pi, -np.pi, np.pi / 2, 3 * np.pi / 2]
    points += [(k + 0.5) * np.log(2.0) for k in range(-126, 128)]   # x log2(e) near half an integer
    points += [k * np.pi / 4 for k in range(-64, 65)]                # octant edges
    x = np.array(points, dtype=F32)
    return np.concatenate([x, np.nextafter(x, F32(np.inf)), np.nextafter(x, F32(-np.inf))])


def random_arguments(n: int, seed: int) -> np.ndarray:
    """Uniform over exp's range, log-uniform in magnitude over [1e-8, 8192], and [-4, 4]."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(ff.EXP_X_MIN - 2, ff.EXP_X_MAX + 2, n)
    b = np.exp(rng.uniform(np.log(1e-8), np.log(ff.TRIG_X_MAX), n)) * rng.choice([-1.0, 1.0], n)
    c = rng.uniform(-4.0, 4.0, n)
    return np.concatenate([a, b, c]).astype(F32)


def same_bits(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Equal as float32 bit patterns (any NaN equals any NaN)."""
    return (a.view(np.uint32) == b.view(np.uint32)) | (np.isnan(a) & np.isnan(b))


def test_exp_error_over_every_argument_of_the_lever_arms_setter():
    """-Ts/eps over the tunable box, exhaustively (9.2e7 floats): within ERROR_UNITS (measured
    1.22), inside the 4 UNIT the float and fixed error models allow a library function."""
    spec = load_spec()
    ts, eps = spec.tunable("sample_time"), spec.tunable("observer_eps")
    worst, where, count = ff.max_error_units("exp", -ts.max / eps.min, -ts.min / eps.max)
    assert count > 9e7
    assert worst <= ff.ERROR_UNITS["exp"], where
    assert max(ff.ERROR_UNITS.values()) < min(float_c.LIBM_ULPS, error_bound.LIBM_ULPS)


@pytest.mark.parametrize("kind, lo, hi, stride", [
    ("exp", ff.EXP_X_MIN, ff.EXP_X_MAX, 101),
    ("sin", 0.0, ff.TRIG_X_MAX, 31), ("cos", 0.0, ff.TRIG_X_MAX, 31),
    ("sin", 1.0, 4.0, 1), ("cos", 1.0, 4.0, 1),      # an arm angle's binades, exhaustively
    ("tanh", 0.0, 45.0, 13), ("tanh", 0.5, 1.0, 1),  # both branches of tanh at 0.625
])
def test_error_over_the_range(kind, lo, hi, stride):
    """Every `stride`-th float32 of [lo, hi] (sin and cos are odd and even by construction: the
    sign is taken off first). The whole ranges, with `python -m codegen.float_functions`: exp
    1.37 UNIT."""
    worst, where, _ = ff.max_error_units(kind, lo, hi, stride)
    assert worst <= ff.ERROR_UNITS[kind], where


def test_within_one_ulp_near_zero_and_at_random_points():
    x = random_arguments(100_000, seed=3)
    for kind in KINDS:
        keep = (x >= F32(ff.EXP_X_MIN)) & (x <= F32(ff.EXP_X_MAX)) if kind == "exp" else np.abs(x) <= ff.TRIG_X_MAX
        exact = ff.EXACT[kind](x[keep].astype(np.float64))
        scale = ff.error_scale(kind, exact)
        assert np.all(np.abs(ff.MODELS[kind](x[keep]) - exact) <= np.spacing(scale.astype(F32))), kind


def test_edges():
    y = ff.expf_model(np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 89.0, -88.0, ff.EXP_X_MAX, ff.EXP_X_MIN],
                               dtype=F32))
    assert y[0] == 1.0 and y[1] == 1.0 and np.isnan(y[2])
    assert y[3] == np.inf and y[4] == 0.0 and y[5] == np.inf and y[6] == 0.0
    assert np.isfinite(y[7]) and y[7] > 3.4e38                     # the largest finite result
    assert y[8] >= np.finfo(F32).tiny                              # the smallest is normal
    edge = np.array([0.0, -0.0, np.nan, np.inf, ff.TRIG_X_MAX, np.nextafter(F32(ff.TRIG_X_MAX), F32(np.inf))],
                    dtype=F32)
    s, c = ff.sinf_model(edge), ff.cosf_model(edge)
    assert s[0] == 0.0 and not np.signbit(s[0]) and s[1] == 0.0 and np.signbit(s[1]) and c[0] == c[1] == 1.0
    assert np.isnan(s[2:4]).all() and np.isnan(c[2:4]).all()
    assert np.isfinite(s[4]) and np.isfinite(c[4]) and np.isnan(s[5]) and np.isnan(c[5])   # beyond: NaN
    t = ff.tanhf_model(np.array([np.inf, -np.inf, 50.0, -50.0, np.nan], dtype=F32))
    assert list(t[:4]) == [1.0, -1.0, 1.0, -1.0] and np.isnan(t[4])


SHIM = """\
#include <stdbool.h>
#include <stdint.h>
[[ functions ]]
void kappa_functions_n(int which, const float *x, float *y, int n)
{
    for (int k = 0; k < n; k++)
        y[k] = which == 0 ? kappa_expf(x[k]) : which == 1 ? kappa_sinf(x[k]) : which == 2 ? kappa_cosf(x[k])
                                                                          : kappa_tanhf(x[k]);
}
"""


@pytest.fixture(scope="module")
def host_functions():
    files = {"functions.c": templating.environment().from_string(SHIM).render(functions=functions_source())}
    lib = ctypes.CDLL(str(shared_library(files, ["functions.c"], BUILD, "functions", "libfunctions.so")))
    f32 = np.ctypeslib.ndpointer(np.float32)
    lib.kappa_functions_n.argtypes = [ctypes.c_int, f32, f32, ctypes.c_int]

    def run(kind: str, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float32)
        y = np.zeros_like(x)
        lib.kappa_functions_n(KINDS.index(kind), x, y, len(x))
        return y
    return run


@pytest.mark.parametrize("kind", KINDS)
def test_host_c_equals_the_model_bit_for_bit(host_functions, kind):
    x = np.concatenate([special_arguments(), random_arguments(300_000, seed=1),
                        np.concatenate(list(ff.floats_between(-100.0, 100.0, stride=997)))])
    mismatch = ~same_bits(host_functions(kind, x), ff.MODELS[kind](x))
    assert not mismatch.any(), x[mismatch][:10]


AVR_DRIVER = """\
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <stdbool.h>
#include <stdint.h>
#include <math.h>
[[ functions ]]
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
        put(kappa_expf(x.f)); put(kappa_sinf(x.f)); put(kappa_cosf(x.f)); put(kappa_tanhf(x.f));
        put(expf(x.f)); put(sinf(x.f)); put(cosf(x.f)); put(tanhf(x.f));   /* avr-libc's */
    }
    GPIOR0 = 9;
    for (;;) {}
}
"""


@pytest.fixture(scope="module")
def avr_results(tmp_path_factory):
    """x, then for each kind (ours, avr-libc's) on the AVR."""
    x = np.concatenate([special_arguments(), random_arguments(300, seed=2)])
    source = templating.environment().from_string(AVR_DRIVER).render(
        functions=functions_source(), n=len(x), bits=", ".join(f"0x{b:08X}UL" for b in x.view(np.uint32)))
    work = tmp_path_factory.mktemp("functions_avr")
    (work / "functions_check.c").write_text(source)
    cmd = ["avr-gcc", "-mmcu=atmega328p", "-Os", "-std=gnu99", "-Wall", "-Wextra", "-Werror",
           str(work / "functions_check.c"), "-lm", "-o", str(work / "functions_check.elf")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = emulator.run_cycles(work / "functions_check.elf", max_cycles=500_000_000, timeout_s=240.0,
                              exit_on_marker=9)
    raw = bytes(v for _, v, reg in run.data if reg == 1)
    y = np.array(struct.unpack(f"<{len(raw) // 4}I", raw), dtype=np.uint32).view(F32).reshape(len(x), 8)
    return x, {kind: (y[:, k], y[:, 4 + k]) for k, kind in enumerate(KINDS)}


@pytest.mark.avr
@avr_only
@pytest.mark.parametrize("kind", KINDS)
def test_avr_equals_the_model_bit_for_bit(avr_results, kind):
    """The same bits on the AVR (avr-gcc's soft float) as on the host: what lets PIL equal SIL."""
    x, results = avr_results
    ours = results[kind][0]
    assert len(ours) == len(x) > 2000
    mismatch = ~same_bits(ours, ff.MODELS[kind](x))
    assert not mismatch.any(), x[mismatch][:10]


@pytest.mark.avr
@avr_only
def test_avr_libc_differs_from_correct_rounding(avr_results):
    """Why these functions exist: on [-4, 4] avr-libc's are not correctly rounded for a large
    share of the arguments (so the host's libm gives other bits), and its expf is off by more
    than the error models' 4 UNIT (measured 6.5 UNIT)."""
    x, results = avr_results
    keep = np.abs(x) <= 4.0
    for kind in KINDS:
        libc = results[kind][1][keep]
        exact = ff.EXACT[kind](x[keep].astype(np.float64))
        scale = ff.error_scale(kind, exact)
        units = np.abs(libc - exact) / (scale * ff.UNIT)
        differ = np.count_nonzero(libc != exact.astype(F32))
        print(f"avr-libc {kind}f on [-4, 4]: up to {units.max():.2f} UNIT, {differ} of {keep.sum()} "
              "not correctly rounded")
        assert differ > 0.1 * keep.sum(), kind
        if kind == "exp":
            assert units[x[keep] <= 0].max() > float_c.LIBM_ULPS
