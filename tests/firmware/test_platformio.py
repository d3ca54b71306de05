"""PlatformIO builds what firmware/Makefile builds: real `pio run -e uno` and `pio run -e uno_fixed`
(PlatformIO from PyPI, the atmelavr platform, Debian's avr-gcc, through the offline kit of
tests/support/platformio.py; skipped, saying why, where the kit is absent) against `make` of the
same committed sources, and the PlatformIO ELF on the emulated board.

What may differ, and why it is no difference in the code:
- the Makefile compiles with -MMD -MP (make's dependency files; SCons scans the includes itself);
- the link lines name the map file in two spellings (-Wl,-Map=F, -Wl,-Map,F), and PlatformIO adds
  -L<its build folder> (no library there) and -Wl,--start-group ... --end-group around the
  generated controller and -lm (a group only rescans archives).
Everything else is equal: every compile line's flags, the link flags, the objects and libraries in
link order, the sizes of .text, .data and .bss to the byte, the image (HEX) byte for byte, and the
generated controller's symbols (address, size, type).
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from support import REPO
from support.platformio import pio
from kappa.host import firmware

ENVS = {"uno": "float", "uno_fixed": "fixed"}
CONTROLLER = {"uno": "kappa_controller", "uno_fixed": "kappa_controller_fixed"}


def test_platformio_ini_lints_clean():
    from platformio.project.config import ProjectConfig

    path = REPO / "platformio.ini"
    assert ProjectConfig.lint(str(path)) == {"errors": [], "warnings": []}
    config = ProjectConfig(str(path))
    assert config.get("env:uno", "platform") == "atmelavr"
    assert config.get("env:uno", "board") == "uno"
    assert not config.has_option("env:uno", "framework")          # bare metal
    assert Path(config.get("platformio", "src_dir")) == REPO / "firmware" / "src"
    # build_unflags runs after build_flags: a flag in both is removed (it was -Os)
    for env in ENVS:
        assert not set(config.get(f"env:{env}", "build_flags")) & set(config.get(f"env:{env}", "build_unflags"))


@dataclass(frozen=True)
class Build:
    """One environment built both ways: the commands each printed, and where the results are."""

    env: str
    pio_log: str
    pio_dir: Path         # <workspace>/build/<env>
    make_log: str
    make_dir: Path

    @property
    def pio_elf(self) -> Path:
        return self.pio_dir / "firmware.elf"

    @property
    def make_elf(self) -> Path:
        return self.make_dir / "kappa.elf"


@pytest.fixture(scope="module")
def builds(tmp_path_factory) -> dict[str, Build]:
    out = {}
    for env, numeric in ENVS.items():
        workspace = tmp_path_factory.mktemp(f"pio-{env}")
        proc = pio(["run", "-e", env, "-v"], workspace)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        make_dir = tmp_path_factory.mktemp(f"make-{env}")
        made = subprocess.run(["make", "-C", str(REPO / "firmware"), f"BUILD={make_dir}",
                               f"GENERATED={firmware.GENERATED_DIR}", f"NUMERIC={numeric}", "all"],
                              capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
        out[env] = Build(env, proc.stdout + proc.stderr, workspace / "build" / env, made.stdout, make_dir)
    return out


def commands(log: str) -> list[list[str]]:
    return [shlex.split(line) for line in log.splitlines() if line.startswith("avr-gcc ")]


def compile_flags(log: str) -> dict[str, list[str]]:
    """Source file name -> the flags of its compile command (output and source left out; -I
    paths absolute, as PlatformIO runs in the repository and the Makefile gives absolute ones)."""
    out = {}
    for words in commands(log):
        if "-c" not in words:
            continue
        flags, source, it = [], None, iter(words[1:])
        for word in it:
            if word == "-o":
                next(it)
            elif word.endswith(".c"):
                source = Path(word).name
            elif word.startswith("-I"):
                flags.append("-I" + str((REPO / word[2:]).resolve()))
            else:
                flags.append(word)
        out[source] = sorted(flags)
    return out


def link_command(log: str) -> tuple[list[str], list[str], list[str]]:
    """(flags, inputs in link order: object names and -l libraries, what is left out) of the
    command that links the ELF."""
    (words,) = [w for w in commands(log) if "-c" not in w]
    flags, inputs, left_out, it = [], [], [], iter(words[1:])
    for word in it:
        if word == "-o":
            next(it)
        elif word.endswith(".o"):
            inputs.append(Path(word).name)
        elif word.startswith("-l"):
            inputs.append(word)
        elif word.startswith("-Wl,-Map"):
            flags.append("-Wl,-Map")
        elif word.startswith("-L") or word in ("-Wl,--start-group", "-Wl,--end-group"):
            left_out.append("-L" if word.startswith("-L") else word)
        else:
            flags.append(word)
    return sorted(flags), inputs, left_out


def section_sizes(elf: Path) -> dict[str, int]:
    out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True, check=True).stdout
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+", out, re.M)}


def symbols(elf: Path) -> dict[str, tuple[str, str, str]]:
    """name -> (address, size, type) of every sized symbol."""
    out = subprocess.run(["avr-nm", "-S", str(elf)], capture_output=True, text=True, check=True).stdout
    return {f[3]: (f[0], f[1], f[2]) for f in (line.split() for line in out.splitlines()) if len(f) == 4}


@pytest.mark.avr
@pytest.mark.parametrize("env", ENVS)
def test_every_source_is_compiled_with_the_makefiles_flags(builds, env):
    b = builds[env]
    pio_flags, make_flags = compile_flags(b.pio_log), compile_flags(b.make_log)
    sources = {p.name for p in (REPO / "firmware" / "src").glob("*.c")} | {f"{CONTROLLER[env]}.c"}
    assert set(pio_flags) == set(make_flags) == sources
    for source in sources:
        made = [f for f in make_flags[source] if f not in ("-MMD", "-MP")]   # make's dependency files
        assert pio_flags[source] == made, source
    # LTO for the firmware's own files, not for the generated controller (the Makefile's choice)
    assert "-flto" not in pio_flags[f"{CONTROLLER[env]}.c"] and "-flto" in pio_flags["app.c"]
    assert ("-DKAPPA_USE_FIXED=1" in pio_flags["main.c"]) == (env == "uno_fixed")
    assert {"-Os", "-std=gnu99", "-DF_CPU=16000000UL", "-DKAPPA_BAUD=115200UL"} <= set(pio_flags["main.c"])
    # and the objects say so: LTO bytecode in the firmware's objects only
    def lto(obj: Path) -> bool:
        return ".gnu.lto_" in subprocess.run(["avr-objdump", "-h", str(obj)], capture_output=True, text=True).stdout
    assert not lto(b.pio_dir / "generated" / f"{CONTROLLER[env]}.o") and lto(b.pio_dir / "src" / "app.o")
    assert "warning:" not in b.pio_log


@pytest.mark.avr
@pytest.mark.parametrize("env", ENVS)
def test_the_same_objects_are_linked_the_same_way(builds, env):
    pio_flags, pio_inputs, pio_left_out = link_command(builds[env].pio_log)
    make_flags, make_inputs, make_left_out = link_command(builds[env].make_log)
    assert pio_flags == make_flags
    assert "-mrelax" in pio_flags and "-flto" in pio_flags and "-Os" in pio_flags
    # the firmware's objects sorted, then the controller (its calls into the soft-float library
    # then reach it with RCALL), then libm
    objects = sorted(f"{p.stem}.o" for p in (REPO / "firmware" / "src").glob("*.c"))
    assert pio_inputs == make_inputs == objects + [f"{CONTROLLER[env]}.o", "-lm"]
    assert make_left_out == [] and sorted(pio_left_out) == ["-L", "-Wl,--end-group", "-Wl,--start-group"]


@pytest.mark.avr
@pytest.mark.parametrize("env", ENVS)
def test_sizes_image_and_controller_symbols_are_the_makefiles(builds, env):
    b = builds[env]
    pio_sizes, make_sizes = section_sizes(b.pio_elf), section_sizes(b.make_elf)
    for section in (".text", ".data", ".bss", ".noinit"):
        assert pio_sizes[section] == make_sizes[section], section          # to the byte
    assert (b.pio_dir / "firmware.hex").read_text() == (b.make_dir / "kappa.hex").read_text()
    # PlatformIO's own memory report counts what firmware.sizes counts
    flash, sram = firmware.sizes(b.make_elf)
    assert f"used {sram} bytes from 2048 bytes" in b.pio_log and f"used {flash} bytes from 32256 bytes" in b.pio_log
    print(f"{env}: flash {flash} B, SRAM {sram} B (PlatformIO and Makefile)")
    # the generated controller's symbols: those its object defines, in both ELFs alike
    obj = b.make_dir / "obj" / f"{CONTROLLER[env]}.o"
    nm = subprocess.run(["avr-nm", "--defined-only", str(obj)], capture_output=True, text=True, check=True).stdout
    names = {line.split()[2] for line in nm.splitlines() if line.split()[1] in "TtDdRrBb"}
    assert {"kappa_step", "kappa_state_init"} <= names
    pio_syms, make_syms = symbols(b.pio_elf), symbols(b.make_elf)
    kept = names & set(make_syms)                      # --gc-sections drops what nothing calls
    assert "kappa_step" in kept and (env == "uno" or "kappa_step_q" in kept)
    assert {n: pio_syms.get(n) for n in kept} == {n: make_syms[n] for n in kept}


# ---------------------------------------------------------------- the PlatformIO ELF runs


@pytest.mark.avr
@pytest.mark.slow
def test_platformio_elf_pil_equals_sil_bit_for_bit_on_fig12(builds):
    from kappa.host.pil import pil_session
    from kappa.host.sil import SilController
    from kappa.sim.scenarios import run_scenario

    with pil_session("sim", elf=builds["uno"].pio_elf) as backend:
        pil = run_scenario("fig12", kappa_backend=backend)
    sil = run_scenario("fig12", kappa_backend=lambda s, t, o, label: SilController(s, t, o, label))
    a, b = pil.run("with ESO").trace, sil.run("with ESO").trace
    assert len(a.u) == len(b.u) == 10001
    np.testing.assert_array_equal(a.u, b.u)             # 0 differing torques
    assert not np.any(a.extras["fault"])


@pytest.mark.avr
@pytest.mark.slow
@pytest.mark.parametrize("env, sample_time_s", [("uno", 0.002), ("uno", 0.001), ("uno_fixed", 0.001)])
def test_platformio_elf_keeps_its_control_period(builds, env, sample_time_s):
    """500 Hz (the default) and 1 kHz (the fastest the spec allows), with the heaviest work a
    period has (the periodic reference, the gyro read every period, telemetry at 100 Hz), armed
    on the emulated board's pins for 2 s: 0 overruns, nothing dropped."""
    from kappa.codegen.specs import load_spec
    from kappa.host.bench_report import period_benchmark

    numeric = ENVS[env]
    manifest = json.loads((firmware.GENERATED_DIR / "kappa_manifest.json").read_text())
    got = period_benchmark(load_spec(), numeric, sample_time_s=sample_time_s, elf=builds[env].pio_elf,
                           manifest=manifest)
    assert got["period_cycles_available"] == round(sample_time_s * 16e6)
    assert got[f"{numeric}_period_steps"] >= 0.95 * 2.0 / sample_time_s
    assert got[f"{numeric}_period_overruns"] == 0 and got[f"{numeric}_period_tx_dropped"] == 0
    assert got[f"{numeric}_period_cycles_max_counted"] == got[f"{numeric}_period_cycles_max"] < 16000
    print(f"{env} at {1 / sample_time_s:g} Hz: longest period {got[f'{numeric}_period_cycles_max']} cycles"
          f" of {got['period_cycles_available']}, 0 overruns")
