"""Shared set-up of the firmware tests (tests/test_firmware_*.py, test_protocol.py, test_pil.py).

Every board here is the real firmware ELF (firmware/Makefile) running in the simavr harness;
nothing fakes the firmware side of the link.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from host import firmware
from host.board import Board
from host.emulator import missing_tools

MISSING = missing_tools()
#: use as `pytestmark = needs_avr` (module) or a decorator list: `@pytest.mark.avr` + `@avr_only`
avr_only = pytest.mark.skipif(bool(MISSING), reason=f"AVR toolchain/simavr absent: {MISSING}")
needs_avr = [pytest.mark.avr, avr_only]


def build_default() -> firmware.BuildResult:
    return firmware.build()


def manifest_of(result: firmware.BuildResult) -> dict:
    return json.loads((result.generated / "kappa_manifest.json").read_text())


def open_board(result: firmware.BuildResult, **kwargs) -> Board:
    """A started emulated board with the firmware of `result` (kwargs go to open_transport)."""
    return Board.open("sim", manifest=manifest_of(result), elf=result.elf, **kwargs)


def have_clang_fuzzer() -> bool:
    return shutil.which("clang") is not None and any(
        Path("/usr/lib").glob("llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a"))
