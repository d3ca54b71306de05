"""kappa (eq. 22) of the fixed-point C: exactly kappa_w (1 with w = 0) whenever the torque was
not clamped, as in float, on the host (SIL) and on the board (PIL).

u and u_unc are rounded separately in fixed point, so their ratio is not kappa_w even where the
clamp did nothing (0.674 at the smallest |u_unc| of fig. 12 before this was fixed). Whether the
clamp acted is decided here independently of the C's kappa_reduction_factor: from the integers
kappa_step_q returns, the torque's integer against the quantised bounds' integers.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed.backend import derived_formats
from kappa.host.sil import SilController, sil_backend
from kappa.sim.disturbances import Sinusoid
from kappa.sim.plant import PlantModel, arm_length_error
from kappa.sim.references import make_reference
from kappa.sim.sensors import Encoder, Gyro, SensorSuite
from kappa.sim.simulate import simulate
from support.fixed import build_and_library, random_cases, random_tunables

N_CASES = 20_000
UNCERTAINTY = 0.2        # +20 % arm lengths, as fig. 12 (sim/experiments/paper/fig12.toml)
GYRO_NOISE_RAD_S = 0.01  # fig. 12's gyro noise [rad/s]


def _kappa_cases(spec, options, seed):
    """(clamped, kappa from the C, u / u_unc in float64, kappa_w) on random integer cases."""
    build, lib = build_and_library(spec, options)
    design = build.design
    rng = np.random.default_rng(seed)
    tunables = random_tunables(design, 8, rng)
    names = design.controller.derived_names
    fmts = {f["macro"]: f["frac"] for f in build.context["formats"]}
    derived_q = lib.derived_of(tunables)
    dfmt = derived_formats(design, design.chosen.program)
    e_lo, e_hi, e_w = names.index("u_lo"), names.index("u_hi"), names.index("law_kappa_w")
    d = lib.new(1)
    out = []
    for row, dq in zip(tunables, derived_q):
        states, inputs = random_cases(build, N_CASES // len(tunables), rng)
        # most of the box saturates the torque: half the cases scaled toward rest (log-uniform
        # factors 1e-4 .. 1), where |u_unc| is small and the separate roundings matter most
        half = len(states) // 2
        scale = 10.0 ** rng.uniform(-4, 0, (half, 1))
        states[:half] = np.round(states[:half] * scale)
        inputs[:half] = np.round(inputs[:half] * scale)
        res = lib.batch(states, inputs, dq)
        u_q, u_unc_q = res[:, 0].astype(np.int64), res[:, 1].astype(np.int64)
        # the torque's integer in the bounds' format: clamped iff it sits on a bound
        shift = dfmt[e_lo].f - fmts["KAPPA_Q_U"]
        u_in_bound_fmt = u_q * 2**shift
        clamped = (u_in_bound_fmt <= int(dq[e_lo])) | (u_in_bound_fmt >= int(dq[e_hi]))
        lib.lib.kappa_fx_derived_put(d, np.ascontiguousarray(dq).ctypes.data)
        u = u_q * 2.0 ** -fmts["KAPPA_Q_U"]
        u_unc = u_unc_q * 2.0 ** -fmts["KAPPA_Q_U_UNC"]
        kappa = np.array([lib.lib.kappa_reduction_factor(ctypes.c_float(a), ctypes.c_float(b), d)
                          for a, b in zip(np.float32(u), np.float32(u_unc))])
        kappa_w = float(np.float32(int(dq[e_w]) * 2.0 ** -dfmt[e_w].f))
        ratio = np.divide(u, u_unc, out=np.full_like(u, kappa_w), where=np.abs(u_unc) > 1e-9)
        out.append((clamped, kappa, ratio, np.full(len(u), kappa_w)))
    return [np.concatenate(parts) for parts in zip(*out)]


@pytest.mark.parametrize("options", [ControllerOptions(), ControllerOptions(model_assisted=True)],
                         ids=["plain", "model-assisted"])
def test_kappa_is_kappa_w_exactly_where_the_torque_is_not_clamped(spec, options):
    clamped, kappa, ratio, kappa_w = _kappa_cases(spec, options, 30)
    free = ~clamped
    assert free.sum() > 1000 and clamped.sum() > 1000  # both kinds of case are there
    np.testing.assert_array_equal(kappa[free], kappa_w[free])
    # where the clamp acted: u / u_unc (float32 division of the converted floats: 2 float32
    # roundings of each operand and one of the quotient, < 4e-7 relative), in [0, kappa_w]
    expected = np.clip(ratio[clamped], 0.0, kappa_w[clamped])
    np.testing.assert_allclose(kappa[clamped], expected, rtol=4e-7, atol=1e-7)


def test_kappa_w_at_the_defaults_is_one(spec):
    *_, kappa_w = _kappa_cases(spec, None, 31)
    assert np.all(kappa_w == 1.0)


def _fig12_like_run(spec, duration_s: float = 3.0):
    """fig. 12's "with ESO" run (time-varying path, arm 20 % long, disturbance, quantised
    encoder and noisy gyro), shortened: the torque never reaches its limit."""
    controller = SilController(spec, numeric="fixed")
    plant = PlantModel(spec, arm_length_error(spec, UNCERTAINTY))
    sensors = SensorSuite(Encoder(math.radians(0.3)), Gyro(50.0, GYRO_NOISE_RAD_S, seed=1))
    return simulate(controller, plant, make_reference("time_varying"), duration_s, sensors,
                    disturbance=Sinusoid())


def test_unsaturated_fixed_sil_run_has_min_kappa_one(spec):
    trace = _fig12_like_run(spec)
    limit = spec.tunable("torque_limit").default
    assert trace.diverged_at_s is None
    assert np.max(np.abs(trace.u)) < limit  # unsaturated, as fig. 12 is
    assert float(np.min(trace.kappa)) == 1.0
    assert np.all(trace.kappa == 1.0)


@pytest.mark.avr
@pytest.mark.slow
def test_fixed_firmware_reports_kappa_one_where_the_torque_is_not_clamped():
    """PIL on the emulated board with the fixed-point firmware (its kappa_reduction_factor is
    the generated one): fig. 12 for 3 s, unsaturated, reports kappa = 1 at every step, the SIL's
    value bit for bit."""
    from kappa.host.pil import PilBackend
    from kappa.sim.scenarios import run_scenario

    overrides = {"duration": 3.0}
    sil = run_scenario("fig12", overrides, kappa_backend=sil_backend("fixed")).run("with ESO").trace
    with PilBackend(numeric="fixed") as backend:
        pil = run_scenario("fig12", overrides, kappa_backend=backend).run("with ESO").trace
    np.testing.assert_array_equal(pil.u, sil.u)
    assert np.all(pil.kappa == 1.0) and np.all(sil.kappa == 1.0)
