"""The generated float32 functions, kappa_expf ... kappa_acosf (codegen/float_functions.py,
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

from support import REPO
from kappa.codegen import float_c, float_functions as ff, templating
from kappa.codegen.fixed import error_bound
from kappa.codegen.host_library import shared_library
from kappa.codegen.specs import load_spec
from kappa.host import emulator


BUILD = REPO / "build" / "float-functions-host"
F32 = np.float32
KINDS = tuple(ff.HELPERS)
ALL = [ff.HELPERS[k] for k in KINDS]
#: where each function's error is measured: its whole range (beyond it the exact value is not a
#: finite float32, or the argument is outside the domain)
RANGES = {"exp": (ff.EXP_X_MIN, ff.EXP_X_MAX), "sin": (-ff.TRIG_X_MAX, ff.TRIG_X_MAX),
          "cos": (-ff.TRIG_X_MAX, ff.TRIG_X_MAX), "tanh": (-np.inf, np.inf), "log": (1.2e-38, np.inf),
          "atan": (-np.inf, np.inf), "sinh": (-89.4, 89.4), "cosh": (-89.4, 89.4), "asin": (-1.0, 1.0),
          "acos": (-1.0, 1.0)}


def functions_source() -> str:
    return templating.environment().get_template("kappa_functions.c.j2").render(**ff.template_context(ALL))


def special_arguments() -> np.ndarray:
    """Thresholds and their neighbours, zeros, infinities, NaN, ties of the reductions."""
    points = [0.0, -0.0, 1.0, -1.0, ff.EXP_X_MIN, ff.EXP_X_MAX, 88.38, 88.72284, -87.33001, 1e-30, -1e-30,
              np.inf, -np.inf, np.nan, 1e10, -1e10, ff.TRIG_X_MAX, -ff.TRIG_X_MAX, ff.TANH_SMALL, ff.TANH_ONE,
              np.pi, -np.pi, np.pi / 2, 3 * np.pi / 2]
    points += [0.5, -0.5, ff.TINY, -ff.TINY, ff.SQRTHF, ff.ATAN_T3P8, -ff.ATAN_T3P8, ff.ATAN_TP8, -ff.ATAN_TP8,
               89.41, -89.41, 3.4e38, 1e-40, -1e-40, 2.0, 0.25]
    points += [(k + 0.5) * np.log(2.0) for k in range(-126, 128)]   # x log2(e) near half an integer
    points += [k * np.pi / 4 for k in range(-64, 65)]                # octant edges
    x = np.array(points, dtype=F32)
    return np.concatenate([x, np.nextafter(x, F32(np.inf)), np.nextafter(x, F32(-np.inf))])


def random_arguments(n: int, seed: int) -> np.ndarray:
    """Uniform over exp's range, log-uniform in magnitude over [1e-8, 8192] and over every
    normal float, [-4, 4], and [-1.1, 1.1] (asin and acos)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(ff.EXP_X_MIN - 2, ff.EXP_X_MAX + 2, n)
    b = np.exp(rng.uniform(np.log(1e-8), np.log(ff.TRIG_X_MAX), n)) * rng.choice([-1.0, 1.0], n)
    c = rng.uniform(-4.0, 4.0, n)
    d = np.exp(rng.uniform(-87.0, 88.0, n)) * rng.choice([-1.0, 1.0], n)
    e = rng.uniform(-1.1, 1.1, n)
    return np.concatenate([a, b, c, d, e]).astype(F32)


def in_range(kind: str, x: np.ndarray) -> np.ndarray:
    lo, hi = RANGES[kind]
    return (x >= lo) & (x <= hi)   # false for NaN


def same_bits(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Equal as float32 bit patterns (any NaN equals any NaN)."""
    return (a.view(np.uint32) == b.view(np.uint32)) | (np.isnan(a) & np.isnan(b))


@pytest.mark.slow
def test_exp_error_over_every_argument_of_the_lever_arms_setter():
    """-Ts/eps over the tunable box, exhaustively (9.2e7 floats): within ERROR_UNITS (measured
    1.22), inside the 4 UNIT the float and fixed error models allow a library function."""
    spec = load_spec()
    ts, eps = spec.tunable("sample_time"), spec.tunable("observer_eps")
    worst, where, count = ff.max_error_units("exp", -ts.max / eps.min, -ts.min / eps.max)
    assert count > 9e7
    assert worst <= ff.ERROR_UNITS["exp"], where
    assert max(ff.ERROR_UNITS.values()) < min(float_c.LIBM_ULPS, error_bound.LIBM_ULPS)


def test_error_units_are_below_the_error_models_allowance():
    """The error models allow any library function LIBM_ULPS (4) units: every generated one is
    inside it (so a spec using them keeps its proven float bounds on the AVR, where avr-libc's
    sinhf and coshf are up to 7.6 UNIT off, test_avr_libc_differs_from_correct_rounding)."""
    assert set(ff.ERROR_UNITS) == set(ff.HELPERS) == set(ff.MODELS) == set(ff.EXACT)
    assert max(ff.ERROR_UNITS.values()) < min(float_c.LIBM_ULPS, error_bound.LIBM_ULPS)


@pytest.mark.parametrize("kind, lo, hi, stride", [
    ("exp", ff.EXP_X_MIN, ff.EXP_X_MAX, 101),
    ("sin", 0.0, ff.TRIG_X_MAX, 31), ("cos", 0.0, ff.TRIG_X_MAX, 31),
    ("sin", 1.0, 4.0, 1), ("cos", 1.0, 4.0, 1),      # an arm angle's binades, exhaustively
    ("tanh", 0.0, 45.0, 13), ("tanh", 0.5, 1.0, 1),  # both branches of tanh at 0.625
    ("log", 1.2e-38, 3.4e38, 131), ("log", 0.5, 2.0, 1),          # both sides of sqrt(1/2) and of 1
    ("atan", 0.0, 3.4e38, 131), ("atan", 0.25, 4.0, 1),           # the three branches
    ("sinh", 0.0, 89.4, 37), ("sinh", 0.5, 2.0, 1), ("cosh", 0.0, 89.4, 37), ("cosh", 88.0, 89.4, 1),
    ("asin", 0.0, 1.0, 53), ("asin", 0.25, 1.0, 1), ("acos", -1.0, 1.0, 101), ("acos", 0.25, 1.0, 1),
])
@pytest.mark.slow
def test_error_over_the_range(kind, lo, hi, stride):
    """Every `stride`-th float32 of [lo, hi] (sin and cos are odd and even by construction: the
    sign is taken off first). The whole ranges, with `python -m kappa.codegen.float_functions`: exp
    1.37 UNIT."""
    worst, where, _ = ff.max_error_units(kind, lo, hi, stride)
    assert worst <= ff.ERROR_UNITS[kind], where


def test_within_the_bound_near_zero_and_at_random_points():
    """Every kind within ERROR_UNITS, and exp, sin, cos and tanh within one ulp of the scale."""
    x = random_arguments(100_000, seed=3)
    for kind in KINDS:
        keep = in_range(kind, x) & (np.abs(x) <= 3e38)
        exact = ff.EXACT[kind](x[keep].astype(np.float64))
        scale = ff.error_scale(kind, exact)
        error = np.abs(ff.MODELS[kind](x[keep]) - exact)
        assert np.all(error <= ff.ERROR_UNITS[kind] * ff.UNIT * scale), kind
        if kind in ("exp", "sin", "cos", "tanh"):
            assert np.all(error <= np.spacing(scale.astype(F32))), kind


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
    g = ff.logf_model(np.array([1.0, 0.0, -0.0, 1e-40, -1.0, np.inf, -np.inf, np.nan, 2.0], dtype=F32))
    assert g[0] == 0.0 and not np.signbit(g[0]) and list(g[1:4]) == [-np.inf] * 3   # subnormals are 0
    assert np.isnan(g[4]) and g[5] == np.inf and np.isnan(g[6:8]).all() and g[8] == F32(np.log(2.0))
    a = ff.atanf_model(np.array([np.inf, -np.inf, 1e-30, -0.0, 1.0], dtype=F32))
    assert a[0] == F32(np.pi / 2) and a[1] == -F32(np.pi / 2) and a[2] == F32(1e-30)
    assert a[3] == 0.0 and np.signbit(a[3]) and a[4] == F32(np.pi / 4)
    h = np.array([0.0, -0.0, np.inf, -np.inf, 89.4, 89.5, np.nan], dtype=F32)
    sh, ch = ff.sinhf_model(h), ff.coshf_model(h)
    assert sh[0] == 0.0 and np.signbit(sh[1]) and list(sh[2:4]) == [np.inf, -np.inf] and ch[0] == ch[1] == 1.0
    assert np.isfinite(sh[4]) and np.isfinite(ch[4]) and sh[5] == ch[5] == np.inf   # cosh(89.42) > FLT_MAX
    assert np.isnan(sh[6]) and np.isnan(ch[6])
    d = np.array([1.0, -1.0, 0.5, np.nextafter(F32(1.0), F32(2.0)), -np.inf, np.nan, 0.0], dtype=F32)
    sa, ca = ff.asinf_model(d), ff.acosf_model(d)
    assert sa[0] == F32(np.pi / 2) and sa[1] == -F32(np.pi / 2) and ca[0] == 0.0 and ca[1] == F32(np.pi)
    assert np.isnan(sa[3:6]).all() and np.isnan(ca[3:6]).all() and ca[6] == F32(np.pi / 2)


SHIM = """\
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
[[ functions ]]
static float (*const FUNCTIONS[])(float) = {[[ names | join(", ") ]]};

void kappa_functions_n(int which, const float *x, float *y, int n)
{
    for (int k = 0; k < n; k++)
        y[k] = FUNCTIONS[which](x[k]);
}
"""


@pytest.fixture(scope="module")
def host_functions():
    files = {"functions.c": templating.environment().from_string(SHIM).render(functions=functions_source(),
                                                                              names=ALL)}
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
[% for name in names %]
        put([[ name ]](x.f));
[% endfor %]
[% for name in names %]
        put([[ name | replace("kappa_", "") ]](x.f));   /* avr-libc's */
[% endfor %]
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
        functions=functions_source(), n=len(x), bits=", ".join(f"0x{b:08X}UL" for b in x.view(np.uint32)), names=ALL)
    work = tmp_path_factory.mktemp("functions_avr")
    (work / "functions_check.c").write_text(source)
    cmd = ["avr-gcc", "-mmcu=atmega328p", "-Os", "-std=gnu99", "-Wall", "-Wextra", "-Werror",
           str(work / "functions_check.c"), "-lm", "-o", str(work / "functions_check.elf")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = emulator.run_cycles(work / "functions_check.elf", max_cycles=500_000_000, timeout_s=240.0,
                              exit_on_marker=9)
    raw = bytes(v for _, v, reg in run.data if reg == 1)
    n = len(KINDS)
    y = np.array(struct.unpack(f"<{len(raw) // 4}I", raw), dtype=np.uint32).view(F32).reshape(len(x), 2 * n)
    return x, {kind: (y[:, k], y[:, n + k]) for k, kind in enumerate(KINDS)}


@pytest.mark.avr
@pytest.mark.parametrize("kind", KINDS)
def test_avr_equals_the_model_bit_for_bit(avr_results, kind):
    """The same bits on the AVR (avr-gcc's soft float) as on the host: what lets PIL equal SIL."""
    x, results = avr_results
    ours = results[kind][0]
    assert len(ours) == len(x) > 2000
    mismatch = ~same_bits(ours, ff.MODELS[kind](x))
    assert not mismatch.any(), x[mismatch][:10]


@pytest.mark.avr
def test_avr_libc_differs_from_correct_rounding(avr_results):
    """Why these functions exist: on [-4, 4] (inside each domain) avr-libc's are not correctly
    rounded for a large share of the arguments (so the host's libm gives other bits), and its
    expf, logf, sinhf and coshf are off by more than the error models' 4 UNIT (measured 6.9,
    4.5, 7.5 and 7.3 UNIT)."""
    x, results = avr_results
    for kind in KINDS:
        keep = (np.abs(x) <= 4.0) & in_range(kind, x)
        libc = results[kind][1][keep]
        exact = ff.EXACT[kind](x[keep].astype(np.float64))
        scale = ff.error_scale(kind, exact)
        with np.errstate(invalid="ignore"):   # 0 / 0 where the exact value is 0: no error
            units = np.where(libc == exact, 0.0, np.abs(libc - exact) / (scale * ff.UNIT))
        differ = np.count_nonzero(libc != exact.astype(F32))
        print(f"avr-libc {kind}f on [-4, 4]: up to {units.max():.2f} UNIT, {differ} of {keep.sum()} "
              "not correctly rounded")
        assert differ > 0.1 * keep.sum(), kind
        if kind in ("exp", "log", "sinh", "cosh"):
            assert units.max() > float_c.LIBM_ULPS, kind
