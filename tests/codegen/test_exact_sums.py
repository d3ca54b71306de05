"""kappa_add / kappa_sub, the additions and subtractions of the generated float step
(codegen/templates/exact_sums.c.j2), on the emulated ATmega328P: bit for bit avr-libc's a + b and
a - b over 200000 cases of every kind (firmware/bench/exact_sums_check.c), and cheaper where a
tracking loop cancels bits. Cycle counts are exact simavr counts."""

from __future__ import annotations

import struct
import subprocess

import pytest

from kappa.host import emulator
from kappa.host.firmware import FIRMWARE_DIR, GENERATED_DIR


pytestmark = pytest.mark.avr

CHECK_SOURCE = FIRMWARE_DIR / "bench" / "exact_sums_check.c"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    elf = tmp_path_factory.mktemp("exact_sums") / "exact_sums_check.elf"
    cmd = ["avr-gcc", "-mmcu=atmega328p", "-Os", "-std=gnu99", "-Wall", "-Wextra", "-Werror",
           "-ffunction-sections", "-fdata-sections", f"-I{GENERATED_DIR}", str(CHECK_SOURCE),
           "-Wl,--gc-sections", "-mrelax", "-lm", "-o", str(elf)]  # the firmware's flags
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return emulator.run_cycles(elf, max_cycles=2_000_000_000, timeout_s=300.0, exit_on_marker=9)


def test_equal_to_avr_libc_bit_for_bit(run):
    raw = bytes(v for _, v, reg in run.data if reg == 1)
    words = struct.unpack(f"<{len(raw) // 4}I", raw)
    *bad, mismatches, fast, cases = words
    examples = [tuple(f"0x{w:08X}" for w in bad[i:i + 4]) for i in range(0, len(bad), 4)]
    assert mismatches == 0, f"(a, b, ours, avr-libc): {examples}"
    assert cases == 200000
    assert 0.3 * cases <= fast <= 0.5 * cases  # the fast path and the library's both exercised


def test_a_cancellation_costs_less_than_half_the_library(run):
    """1.2345678 - 1.2342529 (12 bits cancel): measured 91 cycles against avr-libc's 209; with
    operands of different exponents the check costs 5 cycles before the library's subtraction."""
    cal = run.delta(1, 2)
    ours, library = run.delta(3, 4) - cal, run.delta(5, 6) - cal
    assert ours < 0.5 * library, (ours, library)
    other_ours, other_library = run.delta(7, 8) - cal, run.delta(10, 11) - cal
    assert 0 < other_ours - other_library <= 8, (other_ours, other_library)
