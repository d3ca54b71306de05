"""Building the firmware: Makefile (the build of record), size budget, `kappa build` / `kappa
flash` (their error paths; flashing itself: test_flash.py), and the frame parser under libFuzzer
with ASan and UBSan. platformio.ini, built by real PlatformIO: test_platformio.py."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from support import REPO
from kappa.host import firmware
from kappa.host.cli import main
from support.firmware import build_default, have_clang_fuzzer



@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.mark.avr
def test_makefile_builds_without_warnings(tmp_path):
    gen = firmware.generated_dir_for(None, tmp_path)
    proc = subprocess.run(["make", "-C", str(REPO / "firmware"), f"BUILD={tmp_path}", f"GENERATED={gen}"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "warning" not in (proc.stdout + proc.stderr).lower(), proc.stderr
    assert (tmp_path / "kappa.hex").read_text().startswith(":")
    flash, sram = firmware.sizes(tmp_path / "kappa.elf")
    # of the UNO's 32256 bytes (optiboot has the rest): 17 KB since the motor stage (#30, about 0.9 KB)
    assert flash <= 17 * 1024 and sram <= 1024


@pytest.mark.avr
def test_kappa_build_json(fw, capsys):
    assert main(["build", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["flash_bytes"] == fw.flash_bytes and out["sram_bytes"] == fw.sram_bytes
    assert Path(out["hex"]).exists()


def test_flash_needs_an_existing_port(capsys):
    assert main(["flash", "--port", "/dev/kappa-no-such-port", "--hex", str(REPO / "platformio.ini")]) == 1  # runtime
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "kappa flash: error:" in err
    assert ("no board at /dev/kappa-no-such-port" in err) or ("avrdude not found" in err)


def test_flash_runs_avrdude_with_the_explicit_port(capsys):
    assert main(["flash", "--port", "/dev/ttyACM7", "--hex", str(REPO / "platformio.ini"), "--dry-run"]) == 0
    cmd = capsys.readouterr().out.split()
    assert cmd[:9] == ["avrdude", "-c", "arduino", "-p", "m328p", "-P", "/dev/ttyACM7", "-b", "115200"]


@pytest.mark.slow
@pytest.mark.skipif(not have_clang_fuzzer(), reason="clang / libfuzzer-14-dev absent")
def test_frame_parser_survives_a_million_fuzz_inputs(tmp_path):
    build = tmp_path / "fuzz"
    proc = subprocess.run(["make", "-s", "-C", str(REPO / "firmware" / "fuzz"), f"BUILD={build}"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    t0 = time.monotonic()
    run = subprocess.run([str(build / "fuzz_frame"), "-runs=1000000", "-max_len=160", "-seed=1",
                          f"-artifact_prefix={tmp_path}/"], capture_output=True, text=True, timeout=300)
    elapsed = time.monotonic() - t0
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Done 1000000 runs" in run.stderr
    assert not list(tmp_path.glob("crash-*")) and not list(tmp_path.glob("leak-*"))
    print(f"fuzz: 10^6 inputs in {elapsed:.1f} s")


@pytest.mark.avr
def test_one_megabaud_build_answers():
    """`make BAUD=1000000` (UBRR0 = 1 with U2X: exactly 1 Mbaud at 16 MHz) builds and talks."""
    from support.firmware import open_board

    result = firmware.build(baud=1_000_000)
    assert result.elf.parent.name == "firmware-1000000" and result.flash_bytes <= 17 * 1024   # the motor stage (#30)
    with open_board(result, baudrate=1_000_000) as board:
        board.param_set("telemetry_decimation", 0)
        assert board.hello().spec_name == "lever_arm"
        assert board.pil_step(0.0, 0.0, 0.3, 0.0, 0.0, reset=True)["u"] > 0


def test_firmware_logic_compiles_on_the_host():
    """Only hal_*.c touch AVR registers: everything else builds with the host's gcc, -Werror."""
    src = REPO / "firmware" / "src"
    gen = firmware.generated_dir_for(None, REPO / "build" / "firmware")
    logic = [p for p in sorted(src.glob("*.c")) if not p.name.startswith("hal_")]
    assert {p.name for p in logic} >= {"app.c", "control.c", "frame.c", "params.c", "main.c"}
    for path in logic:
        proc = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fsyntax-only",
                               f"-I{src}", f"-I{gen}", "-DF_CPU=16000000UL", str(path)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
    for path in sorted(src.glob("*.[ch]")):
        if not path.name.startswith("hal_") and path.name != "crc16.h":
            assert "<avr/" not in path.read_text(), path.name
