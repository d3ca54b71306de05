"""Python API over the kappa simavr harness (``firmware/emulator/harness.c``).

Two ways to run AVR firmware (ATmega328P at 16 MHz) in simavr:

* :func:`run_cycles` runs an ELF to completion (or a cycle/time limit) and returns the
  cycle markers the firmware wrote to GPIOR0 (and data bytes written to GPIOR1/2).
* :class:`EmulatedBoard` keeps a board running with UART0 bridged to a pty, so host code
  talks to it with ``serial.Serial(board.port, 115200)`` exactly as to a real UNO. With
  ``bootloader=True`` it is an UNO as shipped, optiboot in its boot section (:func:`bootloader_hex`):
  opening its port resets it into the bootloader, as the DTR line does, so ``avrdude -c arduino``
  (``kappa flash``, ``pio run -t upload``) writes new firmware into it, which it then boots.

Cycle counts are exact simavr cycles (``avr->cycle``); ``cycles / F_CPU_HZ`` is seconds.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from kappa.codegen import paths
from typing import Iterator, Sequence

EMULATOR_DIR = paths.FIRMWARE_DIR / "emulator"
DEFAULT_BUILD_DIR = paths.build_dir("emulator-harness")
HARNESS_NAME = "kappa-simavr"
F_CPU_HZ = 16_000_000
SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")
APT_HINT = "apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev avrdude"
#: optiboot's source in Debian's arduino-core-avr; firmware/emulator/Makefile builds it (`bootloader`)
OPTIBOOT_SOURCE = Path("/usr/share/arduino/hardware/arduino/avr/bootloaders/optiboot/optiboot.c")
BOOTLOADER_NAME = "optiboot_atmega328.hex"

__all__ = [
    "APT_HINT", "F_CPU_HZ", "CycleRun", "EmulatedBoard", "EmulatorError",
    "bootloader_hex", "harness_path", "missing_tools", "run_cycles", "run_make",
]


class EmulatorError(RuntimeError):
    """The harness could not be built, started, or ended abnormally."""


@dataclass(frozen=True)
class CycleRun:
    """Result of one harness run.

    markers: ``(cycle, value)`` per GPIOR0 write; data: ``(cycle, value, reg)`` per
    GPIOR1 (reg 1) / GPIOR2 (reg 2) write; cycles: total cycles at exit; state:
    ``done`` (sleep with interrupts off, or ``exit_on_marker``), ``crashed``,
    ``limit`` (cycle or wall-time limit) or ``stopped`` (signal / parent gone).
    """

    markers: list[tuple[int, int]]
    data: list[tuple[int, int, int]]
    cycles: int
    state: str
    log: str = field(default="", repr=False)

    @property
    def time_s(self) -> float:
        """Emulated time at exit in seconds."""
        return self.cycles / F_CPU_HZ

    def cycle_of(self, value: int, after: int = -1) -> int:
        """Cycle of the first GPIOR0 write of ``value`` at a cycle later than ``after``."""
        for cycle, v in self.markers:
            if v == value and cycle > after:
                return cycle
        raise EmulatorError(f"marker {value} not written (markers: {self.markers[:20]})")

    def delta(self, start: int, end: int) -> int:
        """Cycles from the first ``start`` marker to the first ``end`` marker after it."""
        c0 = self.cycle_of(start)
        return self.cycle_of(end, after=c0) - c0


# ---------------------------------------------------------------- building


def missing_tools(avr_gcc: bool = True) -> list[str]:
    """Names of the tools needed for emulation that are absent (empty list: all there)."""
    missing = [t for t in ("gcc", "make") if shutil.which(t) is None]
    if avr_gcc and shutil.which("avr-gcc") is None:
        missing.append("avr-gcc")
    if not SIMAVR_HEADER.exists():
        missing.append("libsimavr-dev (headers)")
    libdirs = [Path("/usr/lib/x86_64-linux-gnu"), Path("/usr/lib"), Path("/usr/local/lib")]
    if not any(any(d.glob("libsimavr.*")) for d in libdirs if d.is_dir()):
        missing.append("libsimavr")
    return missing


@contextlib.contextmanager
def directory_lock(directory: Path, name: str = ".build.lock") -> Iterator[None]:
    """Serialise work on one directory across processes (pytest-xdist workers)."""
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / name, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def run_make(directory: Path, *targets: str, build_dir: Path | None = None) -> None:
    """Run ``make -C directory [BUILD=build_dir] targets`` under a cross-process lock."""
    build_dir = Path(build_dir) if build_dir else paths.build_dir(Path(directory).name)
    cmd = ["make", "-s", "-C", str(directory), f"BUILD={build_dir}", *targets]
    with directory_lock(build_dir):
        proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise EmulatorError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}\n"
                            f"(toolchain missing? {APT_HINT})")


def harness_path(build: bool = True, build_dir: Path | None = None) -> Path:
    """Path of the ``kappa-simavr`` binary; with ``build`` make it if missing or stale."""
    build_dir = Path(build_dir) if build_dir else DEFAULT_BUILD_DIR
    exe = build_dir / HARNESS_NAME
    if build:
        missing = missing_tools(avr_gcc=False)
        if missing:
            raise EmulatorError(f"cannot build the simavr harness, missing: "
                                f"{', '.join(missing)}; install with: {APT_HINT}")
        run_make(EMULATOR_DIR, build_dir=build_dir)
    if not exe.exists():
        raise EmulatorError(f"{exe} not found (build it with make -C {EMULATOR_DIR})")
    return exe


def bootloader_hex(build_dir: Path | None = None) -> Path:
    """The UNO's bootloader for EmulatedBoard(bootloader=True): optiboot built from the source in
    Debian's arduino-core-avr (firmware/emulator/Makefile, target `bootloader`, which says why the
    HEX that package ships cannot be used as it is)."""
    if not OPTIBOOT_SOURCE.exists():
        raise EmulatorError(f"no optiboot source at {OPTIBOOT_SOURCE}; install it: apt-get install -y arduino-core-avr")
    build_dir = Path(build_dir) if build_dir else DEFAULT_BUILD_DIR
    run_make(EMULATOR_DIR, "bootloader", build_dir=build_dir)
    return build_dir / BOOTLOADER_NAME


def _harness_args(elf: Path | None, *, max_cycles: int | None, timeout_s: float | None,
                  exit_on_marker: int | None, eeprom: Path | None,
                  quadrature: tuple[int, int | None] | None,
                  extra_args: Sequence[str], bootloader: Path | None = None) -> list[str]:
    if elf is not None and not Path(elf).exists():
        raise EmulatorError(f"firmware {elf} not found")
    args: list[str] = []
    if bootloader is not None:
        args += ["--bootloader", str(bootloader)]
    if max_cycles:
        args += ["--max-cycles", str(int(max_cycles))]
    if timeout_s:
        args += ["--timeout", f"{timeout_s:g}"]
    if exit_on_marker is not None:
        args += ["--exit-on-marker", str(exit_on_marker)]
    if eeprom is not None:
        args += ["--eeprom", str(eeprom)]
    if quadrature is not None:
        step_cycles, count = quadrature
        args += ["--quadrature", f"{step_cycles}" + (f":{count}" if count is not None else "")]
    return args + list(extra_args) + ([str(elf)] if elf is not None else [])


def _parse_markers(text: str) -> tuple[list[tuple[int, int]], list[tuple[int, int, int]]]:
    markers: list[tuple[int, int]] = []
    data: list[tuple[int, int, int]] = []
    for line in text.splitlines():
        f = line.split()
        if len(f) == 2 and f[0].isdigit():
            markers.append((int(f[0]), int(f[1])))
        elif len(f) == 3 and f[0].isdigit():
            data.append((int(f[0]), int(f[1]), int(f[2])))
    return markers, data


def _parse_result(marker_text: str, log: str) -> CycleRun:
    cycles, state = None, None
    for line in log.splitlines():
        if line.startswith("CYCLES "):
            cycles = int(line.split()[1])
        elif line.startswith("STATE "):
            state = line.split()[1]
    if cycles is None or state is None:
        raise EmulatorError(f"harness ended without CYCLES/STATE:\n{log[-2000:]}")
    markers, data = _parse_markers(marker_text)
    return CycleRun(markers, data, cycles, state, log)


# ---------------------------------------------------------------- one-shot runs


def run_cycles(elf: Path, max_cycles: int = 100_000_000, timeout_s: float = 60.0, *,
               exit_on_marker: int | None = None, eeprom: Path | None = None,
               quadrature: tuple[int, int | None] | None = None,
               extra_args: Sequence[str] = ()) -> CycleRun:
    """Run ``elf`` free-running until it is done, crashes, or hits a limit.

    max_cycles: cycle limit (16e6 = 1 s emulated); timeout_s: wall-time limit;
    exit_on_marker: stop when this value is written to GPIOR0; eeprom: EEPROM image
    file loaded at start (if it exists) and written back at exit; quadrature:
    ``(step_cycles, edges)`` drives an encoder on PD2/PD3 (negative step = reverse).
    """
    cmd = [str(harness_path())] + _harness_args(
        elf, max_cycles=max_cycles, timeout_s=timeout_s, exit_on_marker=exit_on_marker,
        eeprom=eeprom, quadrature=quadrature, extra_args=extra_args)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s + 10)
    except subprocess.TimeoutExpired as exc:
        raise EmulatorError(f"harness did not stop within {timeout_s + 10:g} s") from exc
    if proc.returncode != 0:
        raise EmulatorError(f"harness failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return _parse_result(proc.stdout, proc.stderr)


# ---------------------------------------------------------------- interactive boards


def _reap(proc: subprocess.Popen, tmp: tempfile.TemporaryDirectory) -> None:
    """Finalizer: make sure the harness process is gone and its files removed."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    for stream in (proc.stdin, proc.stdout):
        if stream:
            stream.close()
    tmp.cleanup()


class EmulatedBoard:
    """A running emulated UNO with UART0 on a pty (``.port``), as a context manager.

    >>> with EmulatedBoard(elf) as board:
    ...     ser = serial.Serial(board.port, 115200, timeout=1.0)

    realtime: throttle to 16 MHz wall-clock time (else the AVR runs free: faster while
    busy, far faster while sleeping); eeprom: EEPROM image file (loaded if it exists,
    written back when the board stops). The harness exits by itself if this process
    dies (it watches its stdin pipe), so boards never outlive their owner.

    bootloader: True (optiboot, :func:`bootloader_hex`) or a HEX file for the boot section. The
    board starts in it, as after its reset pin, and every opening of its port (pyserial, avrdude;
    a TCP client with tcp_port) resets it there, as a UNO's DTR auto-reset does; it runs in real
    time, since optiboot waits 1 s of its own time for avrdude before it starts the application.
    elf may then be None: an erased application section, as on a new chip.
    """

    def __init__(self, elf: Path | None, *, realtime: bool = False, eeprom: Path | None = None,
                 max_cycles: int | None = None,
                 quadrature: tuple[int, int | None] | None = None,
                 extra_args: Sequence[str] = (), start_timeout_s: float = 10.0,
                 tcp_port: int | None = None, bootloader: Path | bool | None = None) -> None:
        if elf is None and not bootloader:
            raise EmulatorError("a board needs firmware: an ELF, or a bootloader to flash one with")
        self.elf = Path(elf) if elf is not None else None
        if bootloader is True:
            bootloader = bootloader_hex()
        self.bootloader = Path(bootloader) if bootloader else None
        self.realtime = realtime or self.bootloader is not None
        self.tcp_port = tcp_port  # UART0 on 127.0.0.1:tcp_port (0: any free port) instead of a pty
        self.eeprom = Path(eeprom) if eeprom is not None else None
        self._args = _harness_args(self.elf, max_cycles=max_cycles, timeout_s=None,
                                   exit_on_marker=None, eeprom=self.eeprom,
                                   quadrature=quadrature, extra_args=extra_args,
                                   bootloader=self.bootloader)
        self.start_timeout_s = start_timeout_s
        self._proc: subprocess.Popen | None = None
        self._port: str | None = None
        self._result: CycleRun | None = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._finalizer: weakref.finalize | None = None

    # -- lifecycle

    def start(self) -> "EmulatedBoard":
        """Start the harness and wait for its pty path."""
        if self._proc is not None:
            raise EmulatorError("board already started")
        self._tmp = tempfile.TemporaryDirectory(prefix="kappa-board-")
        tmp = Path(self._tmp.name)
        self._markers_file = tmp / "markers.txt"
        self._log_file = tmp / "harness.log"
        link = ["--pty"] if self.tcp_port is None else ["--tcp", str(int(self.tcp_port))]
        cmd = [str(harness_path()), *link, "--stdin-watch", "--markers", str(self._markers_file)]
        if self.realtime:
            cmd.append("--realtime")
        with open(self._log_file, "w") as log:
            self._proc = subprocess.Popen(cmd + self._args, stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, stderr=log,
                                          start_new_session=True)
        self._finalizer = weakref.finalize(self, _reap, self._proc, self._tmp)
        line = self._read_line(self.start_timeout_s)
        kind = "PTY " if self.tcp_port is None else "TCP "
        if not line.startswith(kind):
            log_text = self._log_text()
            self.stop()
            raise EmulatorError(f"harness did not report its {kind.strip()} link (got {line!r}):\n{log_text}")
        where = line.split(None, 1)[1].strip()
        self._port = where if self.tcp_port is None else f"socket://127.0.0.1:{where}"
        return self

    def _read_line(self, timeout_s: float) -> str:
        assert self._proc is not None and self._proc.stdout is not None
        fd = self._proc.stdout.fileno()
        buf = b""
        deadline = time.monotonic() + timeout_s
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                break
            chunk = os.read(fd, 256)
            if not chunk:
                break
            buf += chunk
        return buf.decode(errors="replace")

    def _log_text(self) -> str:
        try:
            return self._log_file.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout_s: float = 5.0) -> CycleRun | None:
        """Stop the harness (SIGTERM, then SIGKILL) and return the run's result.

        The EEPROM file, if any, is written by the harness before it exits. Returns
        None if the harness had to be killed and left no result. Idempotent.
        """
        if self._proc is None or self._finalizer is None:
            return self._result
        if self._result is not None or not self._finalizer.alive:
            return self._result
        if self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        try:
            self._result = _parse_result(self.markers_text(), self._log_text())
        except EmulatorError:
            self._result = None
        self._finalizer()          # closes pipes, removes the temp dir
        return self._result

    def wait(self, timeout_s: float) -> CycleRun | None:
        """Wait for the harness to end by itself (firmware done, max_cycles), then stop."""
        if self._proc is None:
            raise EmulatorError("board not started")
        try:
            self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired as exc:
            raise EmulatorError(f"board still running after {timeout_s:g} s") from exc
        return self.stop()

    def __enter__(self) -> "EmulatedBoard":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- state

    @property
    def port(self) -> str:
        """The pty path (e.g. ``/dev/pts/7``) for ``serial.Serial(port, 115200)``, or with
        tcp_port the URL ``socket://127.0.0.1:PORT`` for ``serial.serial_for_url``."""
        if self._port is None:
            raise EmulatorError("board not started")
        return self._port

    @property
    def alive(self) -> bool:
        """True while the harness process runs."""
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        """Process id of the harness (None before start)."""
        return self._proc.pid if self._proc is not None else None

    @property
    def result(self) -> CycleRun | None:
        """The run's result once stopped, else None."""
        return self._result

    def markers_text(self) -> str:
        """Marker lines written so far (the harness flushes every few ms)."""
        try:
            return self._markers_file.read_text()
        except (AttributeError, OSError):
            return ""

    def markers(self) -> list[tuple[int, int]]:
        """GPIOR0 markers ``(cycle, value)`` written so far."""
        return _parse_markers(self.markers_text())[0]

    def data(self) -> list[tuple[int, int, int]]:
        """GPIOR1/2 writes ``(cycle, value, reg)`` so far."""
        return _parse_markers(self.markers_text())[1]

    def wait_marker(self, value: int, timeout_s: float = 5.0) -> int:
        """Wait until the firmware writes ``value`` to GPIOR0; return its cycle."""
        deadline = time.monotonic() + timeout_s
        while True:
            for cycle, v in self.markers():
                if v == value:
                    return cycle
            if not self.alive:
                raise EmulatorError(f"board ended before marker {value}:\n{self._log_text()}")
            if time.monotonic() > deadline:
                raise EmulatorError(f"marker {value} not written within {timeout_s:g} s")
            time.sleep(0.005)
