"""The fast PIL (issue #29): the firmware on a simavr core inside the host process (host.transport_inproc),
its link at 2 Mbaud. Every step is still the firmware's, over the real protocol: the results are SIL's bit
for bit, the same as the pty harness's cycle for cycle, and the emulated UART keeps the chip's byte times.
No wall-clock assertion: cycle and instruction counts are simavr's, exact."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kappa.codegen import protocol as spec
from kappa.host import bench_avr, firmware
from kappa.host.bench_pil import kappa_runs
from kappa.host.board import Board
from kappa.host.pil import SIM_BAUD, PilBackend, pil_session
from kappa.host.protocol import Codec
from kappa.host.sil import SilController
from kappa.host.transport import TransportError, open_transport
from kappa.host.transport_inproc import InProcessLink
from kappa.sim.experiment import load_experiment

pytestmark = pytest.mark.avr

F_CPU = 16_000_000
#: wire bytes of a PIL_STEP and of its PIL_RESULT: COBS(id seq payload crc16) 0x00, one COBS byte
#: for a body under 254 bytes
N_IN = spec.message("pil_step").min_size + 2 + 2 + 2
N_OUT = spec.message("pil_result").min_size + 2 + 2 + 2


def ubrr(baud: int) -> int:
    """UBRR0 as firmware/src/hal_uart.c computes it (U2X0 on: 8 samples a bit)."""
    return (F_CPU // 8 + baud // 2) // baud - 1


def byte_cycles(baud: int) -> int:
    """Cycles of one 8N1 byte (10 bits) at the rate UBRR0 really gives (datasheet table 20-1)."""
    return 10 * 8 * (ubrr(baud) + 1)


@pytest.fixture(scope="module")
def fast_fw():
    return firmware.build(baud=SIM_BAUD)


@pytest.fixture(scope="module")
def slow_fw():
    return firmware.build()


def _manifest(fw) -> dict:
    return json.loads((fw.generated / "kappa_manifest.json").read_text())


def _inputs(n: int):
    """PIL_STEP inputs that sweep the law through saturation and back (no two alike)."""
    t = np.arange(n) * 0.002
    y = 0.8 * np.sin(7.0 * t) + 0.01 * np.cos(31.0 * t)
    return [(float(y[k]), 0.0, float(np.sin(3 * t[k])), float(3 * np.cos(3 * t[k])), float(-9 * np.sin(3 * t[k])))
            for k in range(n)]


def _ready(board: Board) -> Board:
    """As PilController leaves a board: booted (HELLO answered), disarmed, telemetry off."""
    board.hello()
    board.disarm()
    board.param_set("telemetry_decimation", 0)
    return board


def _steps(board: Board, inputs) -> list[dict]:
    _ready(board)
    out = [board.pil_step(*inputs[0], reset=True)]
    return out + [board.pil_step(*x) for x in inputs[1:]]


def test_2_mbaud_is_the_uarts_exact_top_rate():
    """UBRR0 = 0 with U2X0: 16 MHz / 8 = 2 Mbaud exactly, 80 cycles a byte; 115200 is really 117647 (UBRR0 16)."""
    assert ubrr(SIM_BAUD) == 0 and byte_cycles(SIM_BAUD) == 80
    assert ubrr(115200) == 16 and byte_cycles(115200) == 1360


@pytest.mark.slow
def test_fig12_fast_pil_is_bit_exact_with_sil():
    """All 10001 steps of fig12's kappa run on the in-process board at 2 Mbaud: the same torques,
    unconstrained torques and ESO estimates as SIL, bit for bit, and each step's own cycles in the
    range the pty board gives (tests/host/test_pil.py)."""
    experiment = load_experiment("fig12")
    with pil_session("sim") as backend:
        assert (backend.link, backend.baud) == ("inproc", SIM_BAUD)
        ((label, a, _),) = kappa_runs(experiment, backend)    # the baselines run the same either way
        (controller,) = backend.controllers
        (board,) = backend.boards.values()
        assert isinstance(board.serial, InProcessLink)
        cycles_run = board.serial.cycles
    ((_, b, _),) = kappa_runs(experiment, lambda s, t, o, label: SilController(s, t, o, label))
    assert label == "with ESO"
    assert len(a.u) == len(b.u) == 10001
    np.testing.assert_array_equal(a.u, b.u)
    for name in ("u_unc", "xh1", "xh2", "xh3"):
        np.testing.assert_array_equal(a.extras[name], b.extras[name])
    assert not np.any(a.extras["fault"])
    steps = np.array(controller.cycles)
    assert len(steps) == 10001 and 2000 < steps.min() and steps.max() < 6000
    # the chip ran every round trip: at least each step's cycles and the frames' byte times
    assert cycles_run > steps.sum() + 10001 * (N_IN + N_OUT - 4) * byte_cycles(SIM_BAUD)


def test_in_process_and_pty_boards_agree_cycle_for_cycle(fast_fw):
    """The same ELF on the harness behind a pty and on the in-process core: every PIL_RESULT field,
    the step's cycle count included, is the same over 300 steps (one emulation, two links)."""
    inputs = _inputs(300)
    with Board.open("sim", manifest=_manifest(fast_fw), elf=fast_fw.elf) as pty_board:
        pty = _steps(pty_board, inputs)
    with Board.open("sim-inproc", manifest=_manifest(fast_fw), elf=fast_fw.elf) as board:
        fast = _steps(board, inputs)
        markers = board.transport.board.markers()
    assert [r["status"] for r in fast] == [spec.STATUS.value("ok")] * 300
    assert fast == pty
    # simavr's log of the firmware's step markers (GPIOR0: 2 before kappa_step, 3 after) gives each
    # step the count PIL_RESULT reports, to the cycle (as the harness's log does: test_fixed_firmware.py)
    assert bench_avr.marker_intervals(markers, 2, 3) == [r["cycles"] for r in fast]
    assert len({r["cycles"] for r in fast}) > 5 and len({r["u_unc"] for r in fast}) == 300
    saturated = sum(abs(r["u"]) < abs(r["u_unc"]) for r in fast)
    assert 10 < saturated < 290                 # both paths of the clamp


def _round_trips(fw, inputs) -> tuple[list[int], list[int], list[dict]]:
    """Cycles and cycles asleep of the chip per PIL round trip, and the results."""
    with Board.open("sim-inproc", manifest=_manifest(fw), elf=fw.elf) as board:
        link = _ready(board).serial
        board.pil_step(*inputs[0], reset=True)
        cycles, asleep, results = [], [], []
        for x in inputs[1:]:
            c0, s0 = link.cycles, link.sleep_cycles
            results.append(board.pil_step(*x))
            cycles.append(link.cycles - c0)
            asleep.append(link.sleep_cycles - s0)
    return cycles, asleep, results


def test_the_link_takes_the_chips_time_at_either_baud(fast_fw, slow_fw):
    """A round trip is the frames' byte times plus the firmware's work, in emulated cycles: at
    115200 the chip sleeps through most of it waiting for bytes; at 2 Mbaud it has no time to
    sleep and the round trip is over 4 times shorter. The step itself does not change."""
    inputs = _inputs(60)
    assert N_IN == len(Codec().encode("pil_step", flags=0, y=0.5, gyro=0.0, r=0.1, rd=0.0, rdd=0.0)) == 27
    slow, slow_sleep, slow_res = _round_trips(slow_fw, inputs)
    fast, fast_sleep, fast_res = _round_trips(fast_fw, inputs)
    assert [r["cycles"] for r in slow_res] == [r["cycles"] for r in fast_res]
    assert [r["u"] for r in slow_res] == [r["u"] for r in fast_res]
    for baud, trips, sleeps, res in ((115200, slow, slow_sleep, slow_res), (SIM_BAUD, fast, fast_sleep, fast_res)):
        # the first byte of each frame may go straight through the UART's buffers; the others wait their turn
        floor = [r["cycles"] + (N_IN + N_OUT - 4) * byte_cycles(baud) for r in res]
        assert all(t > f for t, f in zip(trips, floor)), (baud, min(np.subtract(trips, floor)))
    assert min(s / t for s, t in zip(slow_sleep, slow)) > 0.5
    assert max(s / t for s, t in zip(fast_sleep, fast)) < 0.05
    assert max(fast) * 4 < min(slow)


def test_a_read_runs_the_core_to_the_end_of_a_frame_and_no_further(fast_fw):
    link = InProcessLink(fast_fw.elf, timeout=1.0)
    try:
        boot = link.read(1)                       # the boot HELLO, unasked
        boot += link.read(link.in_waiting)
        assert boot.endswith(b"\x00") and boot.count(b"\x00") == 1
        link.timeout = 0
        c0 = link.cycles
        assert link.read(1) == b"" and link.cycles == c0   # timeout 0: what has arrived, the core stays
        link.write(Codec().encode("hello_request"))
        assert link.cycles == c0                  # written bytes wait for the core to run
        link.timeout = 1.0
        answer = link.read(1) + link.read(link.in_waiting)
        assert answer.endswith(b"\x00") and answer.count(b"\x00") == 1 and link.in_waiting == 0
        assert link.cycles - c0 > (len(answer) - 2) * byte_cycles(SIM_BAUD)
        assert link.dropped == 0
    finally:
        link.close()


def test_sim_inproc_refuses_what_only_the_harness_does(fast_fw, tmp_path):
    with pytest.raises(TransportError, match="sim-inproc runs the firmware alone"):
        open_transport("sim-inproc", elf=fast_fw.elf, eeprom=tmp_path / "e.bin")
    with pytest.raises(TransportError, match="cannot start the in-process emulated board: cannot read the firmware ELF"):
        open_transport("sim-inproc", elf=tmp_path / "missing.elf")
    # a PIL backend asked for an EEPROM file takes the harness
    assert PilBackend("sim", eeprom=tmp_path / "e.bin").link == "pty"
    assert PilBackend("sim").link == "inproc" and PilBackend("/dev/ttyACM0").baud == 115200
    with pytest.raises(ValueError, match="link must be"):
        PilBackend("sim", link="tcp")


def test_a_core_that_stops_is_a_lost_link_in_one_line(tmp_path):
    """Firmware that sleeps with interrupts off ends simavr's core (cpu_Done): the board's next read
    fails at once with the link lost and why, instead of waiting out the request's timeout."""
    import subprocess

    from kappa.host.transport_inproc import open_inprocess

    src = tmp_path / "halt.c"
    src.write_text("#include <avr/interrupt.h>\n#include <avr/sleep.h>\n"
                   "int main(void) { cli(); sleep_enable(); sleep_cpu(); for (;;) ; }\n")
    elf = tmp_path / "halt.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", "-o", str(elf), str(src)], check=True)
    with Board(open_inprocess(elf, timeout=1.0), timeout=3.0) as board:
        t0 = board.serial.cycles
        with pytest.raises(TransportError, match=r"link to the board \(sim-inproc\) was lost: the emulated core "
                                                 r"has stopped \(done\) at cycle \d+"):
            board.hello()
        assert board.serial.state == "done" and 0 < board.serial.cycles - t0 < 1000
