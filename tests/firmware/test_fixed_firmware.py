"""The fixed-point controller in the firmware (make NUMERIC=fixed, `kappa build --numeric fixed`)
on the emulated board: HELLO says which controller runs, a PIL run is the fixed-point SIL bit
for bit, each step's cycle count is the fixed bench's plus a constant call-site offset, and the
torque limit holds."""

from __future__ import annotations

import collections
import json

import numpy as np
import pytest

from kappa.codegen.specs import load_spec
from kappa.host import bench_avr, firmware
from kappa.host.pil import PilBackend, PilController, PilError
from support.firmware import build_default, open_board

pytestmark = pytest.mark.avr

MARK_STEP_BEGIN, MARK_STEP_END = 2, 3
#: as in test_firmware_loop, the firmware's interval also holds the call's argument loads: here
#: (measured 9) two of the four pointers are the stack addresses of the Q input and output
CALL_SITE_CYCLES_MAX = 12


@pytest.fixture(scope="module")
def fw_fixed():
    return firmware.build(numeric="fixed")


def test_hello_reports_the_numeric_of_each_build(fw_fixed):
    assert fw_fixed.numeric == "fixed" and fw_fixed.elf.parent.name == "firmware-fixed"
    with open_board(fw_fixed) as b:
        assert b.hello().numeric == "fixed"
        assert b.hello().to_json()["numeric"] == "fixed"
    with open_board(build_default()) as b:
        assert b.hello().numeric == "float"


def test_pil_refuses_a_board_running_the_other_controller(fw_fixed):
    spec = load_spec()
    with open_board(build_default()) as b:
        with pytest.raises(PilError, match="needs the fixed controller.*runs the float one.*--numeric fixed"):
            PilController(spec, board=b, numeric="fixed")
    with open_board(fw_fixed) as b:
        with pytest.raises(PilError, match="needs the float controller.*runs the fixed one"):
            PilController(spec, board=b)


def test_fixed_firmware_in_the_loop_is_the_fixed_sil_bit_for_bit(fw_fixed):
    """fig12 for 4 s (arm 20 % long, disturbance, quantised encoder): torque and ESO estimates
    equal the host build of the same C at every step; each reported count is simavr's."""
    from kappa.host.sil import sil_backend
    from kappa.sim.scenarios import run_scenario

    overrides = {"duration": 4.0}
    sil = run_scenario("fig12", overrides, kappa_backend=sil_backend("fixed"))
    with PilBackend(numeric="fixed") as backend:
        pil = run_scenario("fig12", overrides, kappa_backend=backend)
        (board,) = backend.boards.values()
        markers = board.transport.board.markers()
        cycles = backend.controllers[0].cycles
    compared = 0
    for a, b in zip(sil.runs, pil.runs):
        if a.controller_kind != "kappa":
            continue
        np.testing.assert_array_equal(a.trace.u, b.trace.u)
        for key in ("u_unc", "xh1", "xh2", "xh3"):
            np.testing.assert_array_equal(a.trace.extras[key], b.trace.extras[key], err_msg=key)
        compared += len(a.trace.u)
    assert compared >= 2000
    steps = collections.Counter(bench_avr.marker_intervals(markers, MARK_STEP_BEGIN, MARK_STEP_END))
    assert collections.Counter(cycles) == steps  # every step's count, exactly


def test_cycles_per_step_equal_the_fixed_bench_figure(fw_fixed):
    """The recorded inputs of the bench, one PIL_STEP each: the firmware's count is the fixed
    bench's kappa_step_q count plus one constant, sample by sample."""
    from kappa.host.bench_avr import fixed_benchmark

    spec = load_spec()
    bench = fixed_benchmark(spec)
    inputs = bench_avr.recorded_inputs(spec)
    with open_board(fw_fixed) as b:
        b.param_set("telemetry_decimation", 0)
        cycles = [b.pil_step(*(float(x) for x in row), reset=i == 0)["cycles"] for i, row in enumerate(inputs)]
    offsets = collections.Counter(np.array(cycles) - np.array(bench["step_cycles"]))
    (offset,) = offsets
    assert 0 <= offset <= CALL_SITE_CYCLES_MAX, offsets
    print(f"fixed firmware cycles per step = fixed bench + {offset} for all {len(inputs)} samples")


def test_torque_limit_holds_on_the_fixed_firmware(fw_fixed):
    """A reduced limit, set over the protocol: every PIL step's torque stays within it (the
    setter's inward rounding, on the target)."""
    spec = load_spec()
    rng = np.random.default_rng(3)
    with open_board(fw_fixed) as b:
        PilController(spec, {"torque_limit": 0.1}, board=b, numeric="fixed")  # checks and sets the tunables
        assert b.param_get("torque_limit") == pytest.approx(0.1)
        torques = []
        for i in range(200):
            y, r = rng.normal(0.0, 1.0, 2)
            res = b.pil_step(float(y), 0.0, float(r), float(rng.normal(0, 5)), float(rng.normal(0, 50)),
                             reset=i == 0)
            torques.append(res["u"])
    torques = np.array(torques)
    assert np.max(np.abs(torques)) <= np.float32(0.1)
    assert np.max(torques) > 0.0999 and np.min(torques) < -0.0999  # the clamp acts, at the limit


def test_build_and_flash_commands_take_the_numeric(fw_fixed, capsys):
    from kappa.host.cli import main

    assert main(["build", "--numeric", "fixed", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["numeric"] == "fixed" and out["hex"] == str(fw_fixed.hex)
    assert main(["flash", "--port", "/dev/ttyACM7", "--numeric", "fixed", "--dry-run"]) == 0
    assert capsys.readouterr().out.split()[-1] == f"flash:w:{fw_fixed.hex}:i"


def test_a_second_build_reuses_the_generated_fixed_point_c(fw_fixed):
    """The generated sources carry a fingerprint of the spec, options, arithmetic and generator
    sources: an unchanged build does not run the fixed-point design search again."""
    from kappa.codegen.controller import ControllerOptions

    source = fw_fixed.generated / "kappa_controller_fixed.c"
    before = source.stat().st_mtime_ns
    assert firmware.build(numeric="fixed").elf == fw_fixed.elf
    assert source.stat().st_mtime_ns == before
    spec = load_spec()
    keys = {firmware.generator_fingerprint(spec, o, n)
            for o in (ControllerOptions(), ControllerOptions(innovation_limit=None)) for n in firmware.NUMERICS}
    assert len(keys) == 4
