"""Flashing, end to end, with no board: the emulated UNO with optiboot in its boot section
(host.emulator.EmulatedBoard(bootloader=True), the harness's --bootloader), real avrdude through
`kappa flash` and `pio run -t upload`, and the board then running what was written: its boot HELLO
names the new build's spec, and a PIL step equals SIL.

The bootloader is optiboot built from the source in Debian's arduino-core-avr
(firmware/emulator/Makefile says why not the HEX that package ships). Opening the board's port
resets it into the bootloader, as a UNO's DTR line does; optiboot waits 1 s of its own time for
avrdude, then starts the application by a watchdog reset, which the harness turns into a jump to
the boot section again (the BOOTRST fuse), where optiboot sees a watchdog reset and starts the
application.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from support import REPO
from kappa.codegen.specs import load_spec
from kappa.host import firmware
from kappa.host.board import BOOT_HELLO, Board
from kappa.host.cli import main
from kappa.host.emulator import F_CPU_HZ, OPTIBOOT_SOURCE, EmulatedBoard, EmulatorError, bootloader_hex, run_cycles
from kappa.host.transport import open_transport

pytestmark = pytest.mark.avr

needs_optiboot = pytest.mark.skipif(not OPTIBOOT_SOURCE.exists(),
                                    reason="optiboot's source absent (apt-get install -y arduino-core-avr)")
BOOT_SECTION = 0x7E00          # the UNO's fuses: a 256-word boot section, BOOTRST
FLASH_BYTES = 32 * 1024
#: optiboot's timeout: WDTO_1S, 128 Ki cycles of simavr's 128 kHz watchdog oscillator
WDT_1S_CYCLES = 131072 * F_CPU_HZ // 128_000


def hex_records(path: Path) -> dict[int, int]:
    """address -> byte of an Intel HEX file's data records (segment and linear bases applied)."""
    data, base = {}, 0
    for line in path.read_text().split():
        raw = bytes.fromhex(line[1:])
        count, address, kind = raw[0], int.from_bytes(raw[1:3], "big"), raw[3]
        if kind == 0:
            data.update({base + address + i: b for i, b in enumerate(raw[4:4 + count])})
        elif kind == 2:
            base = int.from_bytes(raw[4:6], "big") << 4
        elif kind == 4:
            base = int.from_bytes(raw[4:6], "big") << 16
    return data


@needs_optiboot
def test_optiboot_fits_the_unos_boot_section():
    image = hex_records(bootloader_hex())
    code = [a for a in image if a < 0x7FFE]
    assert min(image) == BOOT_SECTION and max(image) == FLASH_BYTES - 1
    assert len(code) <= 0x7FFE - BOOT_SECTION and max(code) < 0x7FFE     # below the version word
    assert (image[0x7FFE], image[0x7FFF]) == (4, 4)                         # optiboot 4.4


def test_the_harness_refuses_a_bootloader_outside_the_flash(tmp_path):
    """As a programmer would: optiboot as Debian ships it (where it is 532 bytes from 0x7E00) ends
    20 bytes past the ATmega328P's flash."""
    from kappa.host.emulator import harness_path

    beyond = tmp_path / "beyond.hex"
    beyond.write_text(":020000040000FA\n:02800000FFCFB0\n:00000001FF\n")
    assert max(hex_records(beyond)) >= FLASH_BYTES
    proc = subprocess.run([str(harness_path()), "--bootloader", str(beyond), "--max-cycles", "10"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "bootloader HEX outside the flash" in proc.stderr
    shipped = OPTIBOOT_SOURCE.with_name("optiboot_atmega328.hex")
    if shipped.exists() and max(hex_records(shipped)) >= FLASH_BYTES:
        with pytest.raises(EmulatorError, match="outside the flash"):
            run_cycles(firmware.default_elf(), max_cycles=10, extra_args=["--bootloader", str(shipped)])


@needs_optiboot
def test_after_its_reset_pin_the_board_starts_the_firmware_when_optiboot_times_out():
    """Nobody talks to the bootloader: its 1 s watchdog resets the chip, the reset starts in the
    boot section again, and optiboot, seeing a watchdog reset, jumps to the firmware, which then
    runs exactly as it does without a bootloader, one watchdog period (and optiboot's few dozen
    cycles) later."""
    elf = firmware.default_elf()
    plain = run_cycles(elf, max_cycles=2_000_000, timeout_s=30)
    booted = run_cycles(elf, max_cycles=WDT_1S_CYCLES + 2_000_000, timeout_s=60,
                        extra_args=["--bootloader", str(bootloader_hex())])
    assert booted.state == plain.state == "limit"
    delay = booted.markers[0][0] - plain.markers[0][0]
    assert WDT_1S_CYCLES <= delay < WDT_1S_CYCLES + 100, delay - WDT_1S_CYCLES
    shifted = [(c - delay, v) for c, v in booted.markers if c - delay < plain.cycles - 100_000]
    assert len(shifted) > 50 and shifted == plain.markers[:len(shifted)]


@needs_optiboot
def test_a_board_with_only_the_bootloader_waits_in_it():
    """No application (an erased flash below 0x7E00, as on a new chip): optiboot's timeout jumps
    to 0, the erased words run up to the boot section again, and the board cycles between the
    two without crashing, ready for avrdude, as the chip does."""
    from kappa.host.emulator import harness_path

    proc = subprocess.run([str(harness_path()), "--bootloader", str(bootloader_hex()),
                           "--max-cycles", str(3 * WDT_1S_CYCLES), "--markers", "-"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "STATE limit" in proc.stderr and proc.stdout == ""


# ---------------------------------------------------------------- kappa flash, pio upload


def boot_hello(port: str, timeout_s: float = 5.0) -> tuple[Board, dict]:
    """Open the port (which resets the board into optiboot, then the firmware) and wait for the
    firmware's boot HELLO; the board stays open."""
    board = Board(open_transport(port), None, timeout=5.0)
    frame = board.wait("hello", lambda f: f["request_seq"] == BOOT_HELLO, timeout=timeout_s)
    return board, frame


def pil_equals_sil(board: Board, spec, n: int = 300) -> None:
    """n PIL steps of a tracking run with a step in the reference: the board's torques are SIL's."""
    from kappa.host.pil import PilController
    from kappa.host.sil import SilController
    from kappa.sim.interfaces import Measurement, ReferenceSample

    ts = spec.tunable("sample_time").default
    t = np.arange(n) * ts
    y, r, rd = 0.5 * np.sin(4 * t), 0.5 * np.sin(4 * t + 0.3) + 1.5 * (t > 0.3), 2.0 * np.cos(4 * t + 0.3)
    pil, sil = PilController(spec, board=board), SilController(spec)
    out = [[c.step(Measurement(t[k], y[k]), ReferenceSample(r[k], rd[k], 0.0)) for c in (pil, sil)]
           for k in range(n)]
    torques = np.array([[o.torque for o in step] for step in out])
    np.testing.assert_array_equal(torques[:, 0], torques[:, 1])
    assert len(np.unique(torques[:, 1])) > n // 3                 # a torque that changes every step or so


@needs_optiboot
@pytest.mark.slow
def test_kappa_flash_writes_the_board_through_optiboot_and_it_boots_the_new_firmware(capsys):
    """The board runs lever_arm's firmware; `kappa flash --spec damped_pendulum --port PTY`
    builds that spec's firmware, avrdude writes and verifies it through optiboot, and the board
    boots it: kappa flash reads the boot HELLO (spec hash of the new build), and so does a client
    opening the port afterwards, whose PIL steps equal SIL's."""
    spec = load_spec("damped_pendulum")
    with EmulatedBoard(firmware.default_elf(), bootloader=True) as emulated:
        assert main(["flash", "--spec", "damped_pendulum", "--port", emulated.port]) == 0
        err = capsys.readouterr().err
        assert "written and verified by avrdude" in err
        assert f"the board booted it: spec damped_pendulum (hash 0x{spec.hash32:08X}), float" in err
        board, hello = boot_hello(emulated.port)
        with board:
            assert hello["spec_hash"] == spec.hash32 != load_spec().hash32
            board.check(json.loads((firmware.build(spec="damped_pendulum").generated
                                    / "kappa_manifest.json").read_text()))
            pil_equals_sil(board, spec)
        result = emulated.stop()
    # avrdude's opening, kappa flash's check and the client's: three resets by the "DTR line"
    assert result is not None and "PIN_RESETS 3" in result.log


@needs_optiboot
def test_kappa_commands_talk_to_a_board_whose_port_resets_it(capsys):
    """Every UNO as shipped resets when its port opens (DTR), as this emulated board does: the
    first HELLO request reaches optiboot, which drops it and starts the firmware; its boot HELLO
    is taken as the answer (host.board.Board.hello), and the command goes on."""
    with EmulatedBoard(firmware.default_elf(), bootloader=True) as emulated:
        assert main(["param", "get", "prediction_time", "--port", emulated.port]) == 0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@needs_optiboot
@pytest.mark.slow
def test_pio_upload_and_kappa_flash_write_kappa_serve_bootloader(tmp_path):
    """`kappa serve --bootloader` (another process, on TCP) starts with damped_pendulum's
    firmware; `pio run -e uno -t upload --upload-port net:127.0.0.1:PORT` writes PlatformIO's
    build of the committed lever_arm sources through optiboot, the board boots it (HELLO, PIL =
    SIL); then `kappa flash --port socket://127.0.0.1:PORT` writes damped_pendulum back."""
    from support.platformio import pio

    lever_arm, pendulum = load_spec(), load_spec("damped_pendulum")
    firmware.build(spec="damped_pendulum")
    kappa = Path(sys.executable).with_name("kappa")
    serve = subprocess.Popen([str(kappa), "serve", "--bootloader", "--tcp", "0", "--spec", "damped_pendulum",
                              "--eeprom", str(tmp_path / "eeprom.bin")], stdout=subprocess.PIPE, text=True)
    try:
        line = serve.stdout.readline()
        port = int(re.search(r"socket://127\.0\.0\.1:(\d+)", line).group(1))
        assert "optiboot" in line
        board, hello = boot_hello(f"socket://127.0.0.1:{port}")
        board.close()
        assert hello["spec_hash"] == pendulum.hash32
        upload = pio(["run", "-e", "uno", "-t", "upload", "--upload-port", f"net:127.0.0.1:{port}"], tmp_path / "pio")
        assert upload.returncode == 0, upload.stdout[-3000:] + upload.stderr[-2000:]
        written = re.search(r"(\d+) bytes of flash verified", upload.stdout + upload.stderr)
        assert written and int(written.group(1)) == firmware.sizes(tmp_path / "pio" / "build" / "uno" / "firmware.elf")[0]
        board, hello = boot_hello(f"socket://127.0.0.1:{port}")
        with board:
            assert hello["spec_hash"] == lever_arm.hash32
            board.check(json.loads((firmware.GENERATED_DIR / "kappa_manifest.json").read_text()))
            pil_equals_sil(board, lever_arm)
        flashed = subprocess.run([str(kappa), "flash", "--spec", "damped_pendulum", "--port", f"socket://127.0.0.1:{port}"],
                                 capture_output=True, text=True, timeout=120)
        assert flashed.returncode == 0, flashed.stderr
        assert f"the board booted it: spec damped_pendulum (hash 0x{pendulum.hash32:08X})" in flashed.stderr
    finally:
        serve.send_signal(signal.SIGINT)
        rest, _ = serve.communicate(timeout=20)
    assert serve.returncode == 0 and "kappa serve: stopped" in rest


@needs_optiboot
def test_pio_upload_calls_avrdude_as_kappa_flash_does(tmp_path, capsys):
    """No board: avrdude's command line from `pio run -e uno -t upload -v` (it fails at once, no
    one listening on the port) against `kappa flash --dry-run` for the same port: the same
    programmer, part (avrdude.conf's m328p, "ATmega328P"), baud rate, port, no chip erase, and
    images with the same bytes. PlatformIO adds -C (the same avrdude.conf) and, with -v, -v."""
    from support.platformio import pio

    port = f"127.0.0.1:{free_port()}"                   # closed again: nothing listens there
    upload = pio(["run", "-e", "uno", "-t", "upload", "-v", "--upload-port", f"net:{port}"], tmp_path)
    assert upload.returncode != 0 and "Connection refused" in upload.stdout + upload.stderr
    (pio_cmd,) = [line.split() for line in upload.stdout.splitlines() if line.startswith("avrdude ")]
    for spelling in (f"socket://{port}", f"net:{port}"):
        assert main(["flash", "--port", spelling, "--dry-run"]) == 0
        kappa_cmd = capsys.readouterr().out.split()

        def option(cmd, flag):
            return [cmd[i + 1] for i, word in enumerate(cmd) if word == flag]

        assert option(pio_cmd, "-c") == option(kappa_cmd, "-c") == ["arduino"]
        assert option(pio_cmd, "-b") == option(kappa_cmd, "-b") == ["115200"]
        assert option(pio_cmd, "-P") == option(kappa_cmd, "-P") == [f"net:{port}"]
        assert "-D" in pio_cmd and "-D" in kappa_cmd
        # one part: avrdude.conf's entry with id m328p has the description PlatformIO names
        (conf,) = option(pio_cmd, "-C")
        assert Path(conf).resolve() == Path("/etc/avrdude.conf").resolve()
        (part,) = [b for b in re.split(r"\npart\b", Path(conf).read_text()) if re.search(r'\bid\s*=\s*"m328p";', b)]
        desc = re.search(r'\bdesc\s*=\s*"([^"]+)";', part).group(1)
        assert option(kappa_cmd, "-p") == ["m328p"] and option(pio_cmd, "-p") == [desc.lower()] == ["atmega328p"]
        (pio_u,), (kappa_u,) = option(pio_cmd, "-U"), option(kappa_cmd, "-U")
        assert pio_u.startswith("flash:w:") and pio_u.endswith(":i") and kappa_u.startswith("flash:w:") and kappa_u.endswith(":i")
        assert Path(pio_u[8:-2]).read_bytes() == Path(kappa_u[8:-2]).read_bytes()   # the same image
        assert set(pio_cmd) - set(kappa_cmd) <= {"-C", conf, "-v", "atmega328p", pio_u}
