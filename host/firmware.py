"""Building the firmware ELF (firmware/Makefile) and reading its size, for `kappa build`,
the "sim" transport and the tests.

The default spec and options build against the committed `firmware/generated/` (it holds the
files of both back ends); another spec or other options (or a `firmware/generated/` without the
back end's files) are generated first into `<build>/generated` by the back end of `numeric`
(`codegen.backends`: its `firmware_files`), once: `.generated-by` there holds
`generator_fingerprint`. Builds are
serialised across processes (pytest-xdist) by `host.emulator.run_make`'s lock, and make only
rebuilds what changed.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from kappa.codegen import backends, paths
from kappa.codegen.errors import KappaError

FIRMWARE_DIR = paths.FIRMWARE_DIR
GENERATED_DIR = paths.GENERATED_DIR
CODEGEN_DIR = paths.CODEGEN_DIR
DEFAULT_BUILD_DIR = paths.build_dir("firmware")
APT_HINT = "apt-get install -y gcc-avr avr-libc binutils-avr"
FLASH_BYTES = 32768
SRAM_BYTES = 2048
NUMERICS = backends.NUMERICS  # the controller's arithmetic (make NUMERIC=..., codegen.backends)

__all__ = ["BuildResult", "FirmwareError", "NUMERICS", "build", "default_build_dir", "default_elf", "sizes",
           "generated_dir_for"]


class FirmwareError(KappaError):
    """The firmware could not be generated or built."""


@dataclass(frozen=True)
class BuildResult:
    elf: Path
    hex: Path
    generated: Path
    flash_bytes: int  # .text + .data (what avrdude writes)
    sram_bytes: int  # .data + .bss + .noinit (static RAM, before the stack)
    baud: int
    numeric: str = "float"  # the controller's arithmetic: "float" or "fixed"

    def to_json(self) -> dict:
        return {"elf": str(self.elf), "hex": str(self.hex), "generated": str(self.generated),
                "flash_bytes": self.flash_bytes, "sram_bytes": self.sram_bytes,
                "flash_total": FLASH_BYTES, "sram_total": SRAM_BYTES, "baud": self.baud,
                "numeric": self.numeric}


def generated_dir_for(spec_name: str | None, build_dir: Path, options=None, numeric: str = "float") -> Path:
    """Where the generated C for `spec_name`, `options` and `numeric` comes from (generating it
    if needed): the committed firmware/generated for the default spec and options when it holds
    every file the back end's firmware build reads, else build_dir/generated (written by the
    back end's `firmware_files`: for fixed point the float files too, which hold kappa_config.h
    and the manifest)."""
    from kappa.codegen.controller import ControllerOptions
    from kappa.codegen.specs import DEFAULT_SPEC, load_spec

    name = spec_name or DEFAULT_SPEC
    options = (options or ControllerOptions()).validate()
    backend = _backend(numeric)
    wanted = backend.firmware_file_names
    if (name == DEFAULT_SPEC and options == ControllerOptions()
            and all((GENERATED_DIR / f).exists() for f in wanted)):
        return GENERATED_DIR
    return generate_into(load_spec(name), options, numeric, Path(build_dir) / "generated")


def generate_into(spec, options, numeric: str, out: Path) -> Path:
    """The firmware's generated files for a spec object, `options` and `numeric` in `out`
    (the back end's `firmware_files`), written once per generator fingerprint: `.generated-by`
    holds it, and a lock keeps concurrent builds from writing at once."""
    from kappa.codegen import backends
    from kappa.host.emulator import directory_lock

    backend = _backend(numeric)
    out = Path(out)
    with directory_lock(out, ".generate.lock"):
        stamp = out / ".generated-by"
        key = generator_fingerprint(spec, options, backend.numeric)
        if (stamp.exists() and stamp.read_text() == key
                and all((out / f).exists() for f in backend.firmware_file_names)):
            return out  # the fixed-point design: not again for the same inputs
        backends.write_files(backend.firmware_files(spec, options), out)
        stamp.write_text(key)
    return out


def generator_fingerprint(spec, options, numeric: str) -> str:
    """SHA-256 of what the generated files depend on: the spec, the options, the arithmetic and
    the generator's own sources (codegen/**/*.py and templates)."""
    h = hashlib.sha256(f"{spec.hash}|{options.label}|{numeric}".encode())
    for path in sorted(CODEGEN_DIR.rglob("*")):
        if path.suffix in (".py", ".j2"):
            h.update(path.relative_to(CODEGEN_DIR).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def _backend(numeric: str):
    """The back end (codegen.backends) of `numeric`; FirmwareError for another name."""
    from kappa.codegen import backends

    if numeric not in NUMERICS:
        raise FirmwareError(f"numeric must be one of {', '.join(NUMERICS)}, not {numeric!r}")
    return backends.get(numeric)


def default_build_dir(spec: str | None = None, options=None, baud: int = 115200, numeric: str = "float") -> Path:
    """build/firmware for the default spec, options, baud and float; build/firmware-<variant> else."""
    from kappa.codegen.controller import ControllerOptions
    from kappa.codegen.specs import DEFAULT_SPEC

    parts = []
    if spec and spec != DEFAULT_SPEC:
        parts.append(Path(spec).stem)
    if options is not None and options.validate() != ControllerOptions():
        parts.append(options.label)
    if numeric != "float":
        parts.append(numeric)
    if baud != 115200:
        parts.append(str(baud))
    return DEFAULT_BUILD_DIR.with_name("-".join(["firmware", *parts])) if parts else DEFAULT_BUILD_DIR


def build(build_dir: Path | str | None = None, *, spec: str | None = None, options=None,
          baud: int = 115200, generated: Path | str | None = None, numeric: str = "float") -> BuildResult:
    """make -C firmware into build_dir (default: `default_build_dir(spec, options, baud, numeric)`);
    numeric "fixed" runs the fixed-point controller (make NUMERIC=fixed)."""
    from kappa.host.emulator import EmulatorError, run_make

    _backend(numeric)
    if shutil.which("avr-gcc") is None:
        raise FirmwareError(f"avr-gcc not found; install the AVR toolchain: {APT_HINT}")
    build_dir = Path(build_dir or default_build_dir(spec, options, baud, numeric)).resolve()
    gen = Path(generated).resolve() if generated else generated_dir_for(spec, build_dir, options, numeric)
    try:
        run_make(FIRMWARE_DIR, "all", f"GENERATED={gen}", f"BAUD={baud}", f"NUMERIC={numeric}", build_dir=build_dir)
    except EmulatorError as exc:
        raise FirmwareError(str(exc).splitlines()[0] + "\n" + str(exc)) from None
    elf = build_dir / "kappa.elf"
    flash, sram = sizes(elf)
    from kappa.host import manifest_store

    manifest_store.register(gen / "kappa_manifest.json")   # board commands find it by HELLO's hash
    return BuildResult(elf, build_dir / "kappa.hex", gen, flash, sram, baud, numeric)


def default_elf() -> Path:
    """The default firmware ELF, built (or brought up to date) first."""
    return build().elf


def sizes(elf: Path | str) -> tuple[int, int]:
    """(flash bytes, static SRAM bytes) of an ELF from `avr-size -A`."""
    try:
        out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise FirmwareError(f"avr-size failed on {elf}: {exc}; install: {APT_HINT}") from None
    section = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+", out, re.M)}
    flash = section.get(".text", 0) + section.get(".data", 0)
    sram = section.get(".data", 0) + section.get(".bss", 0) + section.get(".noinit", 0)
    return flash, sram
