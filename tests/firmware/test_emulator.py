"""Tests of the simavr harness and host.emulator against real test firmware.

The firmware side is never faked: every test builds firmware/emulator/test_fw/*.c with
avr-gcc and runs it in simavr through firmware/emulator/harness.c.
"""

from __future__ import annotations

import os
import random
import subprocess
import time
from pathlib import Path

import pytest
import serial

from kappa.codegen import paths
from kappa.host.emulator import (EMULATOR_DIR, F_CPU_HZ, EmulatedBoard, EmulatorError,
                           harness_path, missing_tools, run_cycles, run_make)

pytestmark = pytest.mark.avr

TEST_FW = EMULATOR_DIR / "test_fw"
TEST_FW_BUILD = paths.build_dir("test_fw")
UART_CYCLES_PER_BYTE = 17 * 8 * 11   # U2X, UBRR 16: 136 cycles/bit; simavr counts 11 bits/byte
WDT_15MS_CYCLES = 2048 * F_CPU_HZ // 128_000   # simavr: 2048 WDT clocks at 128 kHz = 256000
WDRF = 1 << 3


@pytest.fixture(scope="session")
def fw() -> dict[str, Path]:
    """Build the test firmwares (locked: safe under pytest-xdist)."""
    run_make(TEST_FW, build_dir=TEST_FW_BUILD)
    return {name: TEST_FW_BUILD / f"{name}.elf"
            for name in ("markers", "uart_echo", "watchdog", "encoder", "crash")}


def read_exactly(ser: serial.Serial, n: int, timeout_s: float = 10.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += ser.read(n - len(got))
    return got


# ---------------------------------------------------------------- cycle markers


def test_marker_deltas_are_exact(fw: dict[str, Path]) -> None:
    run = run_cycles(fw["markers"], max_cycles=1_000_000, timeout_s=20)
    assert run.state == "done"          # cli(); sleep_cpu() ends the run
    assert [v for _, v in run.markers] == [1, 2, 3, 4]
    # The marker cycle is taken at the start of the `out 0x1e` instruction. Between the
    # first and second out: out (1) + delay loop (exactly N) + `ldi r24,2` (1) = N + 2.
    assert run.delta(1, 2) == 1000 + 2
    assert run.delta(3, 4) == 3000 + 2
    # independent of that overhead: the two loops differ by exactly 2000 cycles
    assert run.delta(3, 4) - run.delta(1, 2) == 2000


def test_exit_on_marker_stops_the_run(fw: dict[str, Path]) -> None:
    run = run_cycles(fw["markers"], exit_on_marker=2, timeout_s=20)
    assert run.state == "done"
    assert [v for _, v in run.markers] == [1, 2]
    assert run.cycles == run.cycle_of(2) + 1      # stopped right after that `out`


def test_cycle_limit(fw: dict[str, Path]) -> None:
    run = run_cycles(fw["uart_echo"], max_cycles=200_000, timeout_s=20)
    assert run.state == "limit"
    # a sleeping core advances up to ~1000 cycles per step, so allow one step of overshoot
    assert 200_000 <= run.cycles <= 200_000 + 1001


def test_crash_is_reported(fw: dict[str, Path]) -> None:
    run = run_cycles(fw["crash"], max_cycles=1_000_000, timeout_s=20)
    assert run.state == "crashed"
    assert [v for _, v in run.markers] == [1]
    assert run.cycles < 1_000_000


def test_harness_reports_bad_elf(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.elf"
    bogus.write_bytes(b"not an elf")
    with pytest.raises(EmulatorError):
        run_cycles(bogus, timeout_s=5)


# ---------------------------------------------------------------- UART bridge


def test_uart_echo_roundtrip_1000_random_bytes(fw: dict[str, Path]) -> None:
    data = bytes(random.Random(1).randrange(256) for _ in range(1000))
    with EmulatedBoard(fw["uart_echo"]) as board:
        board.wait_marker(1)             # firmware has enabled the UART
        with serial.Serial(board.port, 115200, timeout=0.5) as ser:
            ser.write(data)
            got = read_exactly(ser, len(data))
            extra = ser.read(16)
        assert board.alive
        result = board.stop()
    assert len(got) == len(data)
    assert got == data.upper()           # bytes.upper(): only a-z change
    assert extra == b""
    assert result is not None and result.state == "stopped"
    assert (0xEE, 1) not in [(v, r) for _, v, r in result.data]   # no firmware overflow
    assert not board.alive


def test_realtime_board_runs_at_wire_speed(fw: dict[str, Path]) -> None:
    data = os.urandom(500)
    with EmulatedBoard(fw["uart_echo"], realtime=True) as board:
        board.wait_marker(1)
        with serial.Serial(board.port, 115200, timeout=0.5) as ser:
            t0 = time.monotonic()
            ser.write(data)
            got = read_exactly(ser, len(data))
            elapsed_s = time.monotonic() - t0
    assert got == data.upper()
    # 500 bytes out at 1496 cycles each take 46.75 ms of emulated time. The harness lets the AVR
    # fall up to 20 ms behind the wall clock before its time base slips, and races to catch up
    # within that (firmware/emulator/harness.c, realtime_wait), so the wall time is at least
    # 46.75 - 20 ms; without --realtime the same echo takes a few ms.
    catch_up_s = 0.020
    assert elapsed_s >= len(data) * UART_CYCLES_PER_BYTE / F_CPU_HZ - catch_up_s


def test_two_boards_in_parallel(fw: dict[str, Path]) -> None:
    with EmulatedBoard(fw["uart_echo"]) as a, EmulatedBoard(fw["uart_echo"]) as b:
        assert a.port != b.port
        a.wait_marker(1)
        b.wait_marker(1)
        with serial.Serial(a.port, 115200, timeout=0.5) as sa, \
                serial.Serial(b.port, 115200, timeout=0.5) as sb:
            sa.write(b"board a")
            sb.write(b"board b")
            assert read_exactly(sa, 7) == b"BOARD A"
            assert read_exactly(sb, 7) == b"BOARD B"
        assert a.pid != b.pid


def test_board_cleans_up_process(fw: dict[str, Path]) -> None:
    board = EmulatedBoard(fw["uart_echo"]).start()
    pid = board.pid
    assert board.alive
    board.stop()
    board.stop()                         # idempotent
    assert not board.alive
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_tcp_bridge(fw: dict[str, Path]) -> None:
    proc = subprocess.Popen([str(harness_path()), "--tcp", "0", "--stdin-watch",
                             str(fw["uart_echo"])], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        kind, port = proc.stdout.readline().split()
        assert kind == "TCP"
        for _ in range(2):               # a second client after the first one left
            ser = serial.serial_for_url(f"socket://127.0.0.1:{port}", timeout=0.5)
            ser.write(b"hello tcp")
            assert read_exactly(ser, 9) == b"HELLO TCP"
            # a client while this one is connected is closed at once (not left waiting)
            other = serial.serial_for_url(f"socket://127.0.0.1:{port}", timeout=2.0)
            with pytest.raises(serial.SerialException, match="disconnected"):
                other.read(1)
            other.close()
            ser.write(b"still")
            assert read_exactly(ser, 5) == b"STILL"  # the first client is served on
            ser.close()
    finally:
        proc.stdin.close()               # harness stops when its stdin closes
        proc.wait(timeout=10)
        err = proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
    assert "STATE stopped" in err


# ---------------------------------------------------------------- watchdog and EEPROM


def boots(run) -> list[tuple[int, int, int]]:
    """(cycle, boot count, MCUSR) per boot of the watchdog firmware."""
    count = [(c, v) for c, v, r in run.data if r == 1]
    mcusr = [v for _, v, r in run.data if r == 2]
    return [(c, n, m) for (c, n), m in zip(count, mcusr)]


def test_watchdog_resets_and_eeprom_persists(fw: dict[str, Path], tmp_path: Path) -> None:
    ee = tmp_path / "eeprom.bin"
    first = run_cycles(fw["watchdog"], max_cycles=1_000_000, eeprom=ee, timeout_s=20)
    assert first.state == "limit"
    b = boots(first)
    assert [n for _, n, _ in b] == [1, 2, 3, 4]       # 4 boots in 1e6 cycles
    assert [m & WDRF for _, _, m in b] == [0, WDRF, WDRF, WDRF]
    for (c0, _, _), (c1, _, _) in zip(b, b[1:]):       # WDT period + boot code
        assert WDT_15MS_CYCLES <= c1 - c0 < WDT_15MS_CYCLES + 1000
    image = ee.read_bytes()
    assert len(image) == 1024
    assert image[:2] == (4).to_bytes(2, "little") and set(image[2:]) == {0xFF}

    second = run_cycles(fw["watchdog"], max_cycles=1_000_000, eeprom=ee, timeout_s=20)
    assert [n for _, n, _ in boots(second)] == [5, 6, 7, 8]
    assert boots(second)[0][2] & WDRF == 0             # a new run is a power-on
    assert ee.read_bytes()[:2] == (8).to_bytes(2, "little")


def test_board_writes_eeprom_on_stop(fw: dict[str, Path], tmp_path: Path) -> None:
    ee = tmp_path / "eeprom.bin"
    ee.write_bytes((41).to_bytes(2, "little") + b"\xff" * 1022)
    with EmulatedBoard(fw["watchdog"], eeprom=ee) as board:
        deadline = time.monotonic() + 10
        while not board.data() and time.monotonic() < deadline:
            time.sleep(0.01)
        result = board.stop()
    assert result is not None
    first_count = [v for _, v, r in result.data if r == 1][0]
    assert first_count == 42
    assert int.from_bytes(ee.read_bytes()[:2], "little") >= 42


# ---------------------------------------------------------------- pins (encoder hook)


@pytest.mark.parametrize("step_cycles, edges", [(1000, 400), (-700, 123)])
def test_quadrature_edges_reach_int0_int1(fw: dict[str, Path], step_cycles: int,
                                          edges: int) -> None:
    run = run_cycles(fw["encoder"], max_cycles=5_000_000, exit_on_marker=2,
                     quadrature=(step_cycles, edges), timeout_s=20)
    assert run.state == "done"
    lo = [v for _, v, r in run.data if r == 1][-1]
    hi = [v for _, v, r in run.data if r == 2][-1]
    count = int.from_bytes(bytes([lo, hi]), "little", signed=True)
    assert count == (edges if step_cycles > 0 else -edges)
