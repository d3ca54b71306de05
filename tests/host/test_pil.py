"""Processor in the loop: the firmware on the emulated board computes every step of a paper
scenario over the real protocol (PIL_STEP) and matches the SIL run of the same generated C."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from support import SPECS
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.specs import load_spec
from kappa.host.cli import main
from kappa.host.pil import PilController, PilError, pil_session
from kappa.host.sil import SilController
from kappa.sim.scenarios import EXACT_MODEL, run_scenario
from support.firmware import build_default, open_board

pytestmark = pytest.mark.avr


@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.fixture(scope="module")
def fig12_pil(fw):
    with pil_session("sim", elf=fw.elf) as backend:
        pil = run_scenario("fig12", kappa_backend=backend)
        (controller,) = backend.controllers
    return pil, controller


def test_fig12_pil_matches_sil(fig12_pil):
    pil, controller = fig12_pil
    sil = run_scenario("fig12", kappa_backend=lambda s, t, o, label: SilController(s, t, o, label))
    a, b = pil.run("with ESO").trace, sil.run("with ESO").trace
    assert len(a.t) == len(b.t) == 10001
    rms = float(np.sqrt(np.mean((a.x1 - b.x1) ** 2)))
    assert rms <= 1e-4, rms
    # float32 on both sides with the same rounding: in practice bit-identical
    np.testing.assert_array_equal(a.u, b.u)
    assert not np.any(a.extras["fault"])
    cycles = np.array(controller.cycles)
    assert len(cycles) == 10001 and 2000 < cycles.min() and cycles.max() < 6000


def test_pil_matches_sil_bit_for_bit_after_tuning(fw):
    """A retuned observer (eps = 0.03): the board's setter and the SIL library's compute the same
    gains, exp(-Ts/eps) being kappa_expf on both. With libm's expf (avr-libc's against glibc's)
    2480 of these 2501 torques differed, 7e-5 rad RMS in angle."""
    settings = {"eps": 0.03, "duration": 5.0}
    with pil_session("sim", elf=fw.elf) as backend:
        pil = run_scenario("fig12", settings, kappa_backend=backend)
    sil = run_scenario("fig12", settings, kappa_backend=lambda s, t, o, label: SilController(s, t, o, label))
    a, b = pil.run("with ESO").trace, sil.run("with ESO").trace
    assert len(a.u) == len(b.u) == 2501
    np.testing.assert_array_equal(a.u, b.u)


def test_model_assisted_pil_matches_sil_bit_for_bit():
    """fig4's law keeps the model's cos(theta) (firmware built for those options): kappa_cosf on
    both sides. With libm's cosf 1251 of the first 1501 torques at h = 0.05 differed."""
    with pil_session("sim") as backend:
        pil = run_scenario("fig4", {"duration": 2.0}, kappa_backend=backend)
    sil = run_scenario("fig4", {"duration": 2.0}, kappa_backend=lambda s, t, o, label: SilController(s, t, o, label))
    assert [r.label for r in pil.runs] == [r.label for r in sil.runs] == ["h=0.05", "h=0.2"]
    for a, b in zip(pil.runs, sil.runs):
        assert len(a.trace.u) == 1001
        np.testing.assert_array_equal(a.trace.u, b.trace.u)


EVERY_FUNCTION = SPECS / "every_function.py"


def test_pil_matches_sil_bit_for_bit_with_every_generated_function():
    """tests/specs/every_function.py's model calls atan, sinh, cosh, log, asin and acos; with a
    model-assisted law the step evaluates them (and sin, cos) every sample. Over a trajectory
    that sweeps the angle across [-3, 3] rad and the rate across [-15, 15] rad/s the board and
    the SIL library give the same torques and estimates, bit for bit: kappa_*f on both, where
    avr-libc's functions are not correctly rounded for 13 to 55 % of the arguments
    (tests/test_float_functions.py) and glibc's give other bits. With libm's for these six, 142
    of the 1500 torques differed."""
    from kappa.codegen.generate import render
    from kappa.host import firmware
    from kappa.host.board import Board
    from kappa.sim.interfaces import Measurement, ReferenceSample

    spec = load_spec(str(EVERY_FUNCTION))
    options = ControllerOptions(model_assisted=True)
    c_code = re.sub(r"/\*.*?\*/", "", render(spec, options)["kappa_controller.c"], flags=re.S)
    called = set(re.findall(r"\b(kappa_[a-z]+f|[a-z]+f)\(", c_code))   # -Werror: a defined one is used
    assert {"kappa_atanf", "kappa_sinhf", "kappa_coshf", "kappa_logf", "kappa_asinf", "kappa_acosf"} <= called
    assert called & {"atanf", "sinhf", "coshf", "logf", "asinf", "acosf", "sinf", "cosf", "expf"} == set()
    fw = firmware.build(spec=str(EVERY_FUNCTION), options=options)
    n, ts = 1500, spec.tunable("sample_time").default
    t = np.arange(n) * ts
    y = 3.0 * np.sin(5.0 * t)                              # rate up to 15 rad/s
    r, rd, rdd = 2.0 * np.sin(3.0 * t), 6.0 * np.cos(3.0 * t), -18.0 * np.sin(3.0 * t)
    with Board.open("sim", manifest=json.loads((fw.generated / "kappa_manifest.json").read_text()),
                    elf=fw.elf) as board:
        pil = PilController(spec, None, options, board=board)
        sil = SilController(spec, None, options)
        first = (Measurement(0.0, y[0]), ReferenceSample(r[0], rd[0], rdd[0]))
        pil.reset(*first)
        sil.reset(*first)
        out = [[c.step(Measurement(t[k], y[k]), ReferenceSample(r[k], rd[k], rdd[k])) for c in (pil, sil)]
               for k in range(n)]
    np.testing.assert_array_equal([o[0].torque for o in out], [o[1].torque for o in out])
    for name in ("u_unc", "xh1", "xh2", "xh3"):   # before the clamp, and the estimates
        np.testing.assert_array_equal([o[0].extras[name] for o in out], [o[1].extras[name] for o in out])
    u_unc = np.array([o[1].extras["u_unc"] for o in out])
    assert np.count_nonzero(np.abs(u_unc) < 1.0) > 100 and len(np.unique(u_unc)) == n   # no step repeats


def test_closed_loop_step_cycles_meet_3500(fig12_pil):
    """Issue #3's 3500 cycles, in closed loop: fig12 on the board (10001 steps of a loop that
    tracks well, so the sums cancel bits; measured max 3445, mean 3168). With avr-libc's own
    add/sub (before exact_sums.c.j2) the same run peaked at 3691."""
    from kappa.host import bench_report

    _, controller = fig12_pil
    # PIL counts the call site too (the bench's figure + 6 cycles, test_firmware_loop.py)
    assert max(controller.cycles) - 6 <= bench_report.TARGET_STEP_CYCLES["float"]


def test_pil_refuses_a_board_for_another_spec(fw):
    with open_board(fw) as board:
        with pytest.raises(PilError, match=r"board runs spec 'lever_arm' \(hash 0x[0-9A-F]{8}\), not 'damped_pendulum'"):
            PilController(load_spec("damped_pendulum"), board=board)


def test_pil_refuses_other_controller_options(fw):
    with open_board(fw) as board:
        with pytest.raises(PilError, match="generated for current-plain-observer"):
            PilController(load_spec(), options=EXACT_MODEL, board=board)
        with pytest.raises(PilError, match="needs controller options current-plain-observer-innovnone"):
            PilController(load_spec(), options=ControllerOptions(innovation_limit=None), board=board)
        PilController(load_spec(), options=ControllerOptions(), board=board)   # the firmware's own


def test_pil_applies_every_tunable_and_reports_it(fw):
    with open_board(fw) as board:
        c = PilController(load_spec(), {"prediction_time": 0.15, "observer_eps": 0.03}, board=board)
        assert board.param_get("prediction_time") == pytest.approx(0.15)
        assert board.param_get("observer_eps") == pytest.approx(0.03)
        assert board.param_get("telemetry_decimation") == 0
        assert c.sample_time == pytest.approx(0.002)


def test_kappa_pil_json_has_the_shape_of_kappa_sim(fw, capsys):
    assert main(["pil", "fig12", "--duration", "1", "--json"]) == 0
    captured = capsys.readouterr()
    pil = json.loads(captured.out)
    # the board's own step counts go to stderr: one line per kappa run, 501 steps at Ts = 2 ms
    assert re.search(r"board step, with ESO: \d{4}-\d{4} cycles \(mean \d{4}\) over 501 steps",
                     captured.err), captured.err
    assert main(["sim", "fig12", "--duration", "1", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert pil.keys() == sim.keys()
    assert [r["label"] for r in pil["runs"]] == [r["label"] for r in sim["runs"]]
    assert [r.keys() for r in pil["runs"]] == [r.keys() for r in sim["runs"]]
    for p, s in zip(pil["runs"], sim["runs"]):      # float32 firmware vs float64 Python law
        assert p["rms_error_rad"] == pytest.approx(s["rms_error_rad"], rel=1e-3, abs=1e-5)
