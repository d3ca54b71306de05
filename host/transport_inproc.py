"""The emulated board inside this process: libsimavr through ctypes, for a fast PIL.

`open_inprocess(elf)` returns a `Transport` whose `serial` is an `InProcessLink`: the pyserial
calls `host.board.Board` makes (write, read, in_waiting, timeout, close) on a simavr core that runs
the real firmware ELF in this process (``firmware/emulator/inproc.c``, built into
``libkappa-simavr.so`` beside the harness). The core is the harness's (ATmega328P at 16 MHz,
exact cycles, the UART's byte timing at the baud the firmware set); what differs is that it runs
only while the host waits for it: `read` runs it until the firmware has written a frame
delimiter (0x00) to UDR0, or the read's timeout has passed. A round trip is then one function
call that runs the cycles the firmware needs to answer, with no pty, no poll interval and no
second process to wait for on a shared machine (host.emulator's pty board spends most of a
PIL_STEP in `select` waiting for the harness process to be scheduled).

Lockstep is the point: emulated time passes only inside `read` (with a timeout > 0), so a board
left alone does not run ahead. That suits PIL (the board is disarmed and answers requests); a
board that must keep time by itself (armed, telemetry at a wall-clock rate, `kappa serve`)
belongs on the harness (host.emulator.EmulatedBoard).

Hand-written because no library offers libsimavr from Python (simavr has no Python binding in
Debian or PyPI); the C side is a few functions over the same calls harness.c makes.
"""

from __future__ import annotations

import ctypes
import time
from pathlib import Path

__all__ = ["InProcessLink", "library_path", "open_inprocess", "RUN_CHUNK_CYCLES"]

#: cycles one ksim_run may take before the host checks the read's wall-clock deadline (10 ms of the
#: chip's time, a few ms of wall time; a PIL round trip at 2 Mbaud takes about 16500)
RUN_CHUNK_CYCLES = 160_000
FRAME_DELIMITER = 0x00
KSIM_STOP_BYTE, KSIM_BUDGET, KSIM_DONE, KSIM_CRASHED = range(4)
LIBRARY_NAME = "libkappa-simavr.so"

_lib: ctypes.CDLL | None = None


class _Mark(ctypes.Structure):
    """ksim_mark_t: one GPIOR0/1/2 write (inproc.c)."""
    _fields_ = [("cycle", ctypes.c_uint64), ("value", ctypes.c_uint32), ("reg", ctypes.c_uint32)]


def library_path(build: bool = True) -> Path:
    """``libkappa-simavr.so`` in the harness's build folder (firmware/emulator/Makefile, target
    ``inproc``), made first if missing or stale."""
    from kappa.host import emulator

    if build:
        missing = emulator.missing_tools(avr_gcc=False)
        if missing:
            raise emulator.EmulatorError(f"cannot build {LIBRARY_NAME}, missing: {', '.join(missing)};"
                                         f" install with: {emulator.APT_HINT}")
        emulator.run_make(emulator.EMULATOR_DIR, "inproc", build_dir=emulator.DEFAULT_BUILD_DIR)
    return emulator.DEFAULT_BUILD_DIR / LIBRARY_NAME


def _library() -> ctypes.CDLL:
    global _lib
    if _lib is None:
        lib = ctypes.CDLL(str(library_path()))
        p, u64, i = ctypes.c_void_p, ctypes.c_uint64, ctypes.c_int
        for name, res, args in (
                ("ksim_open", p, [ctypes.c_char_p]), ("ksim_close", None, [p]),
                ("ksim_error", ctypes.c_char_p, []),
                ("ksim_write", None, [p, ctypes.c_char_p, i]), ("ksim_read", i, [p, ctypes.c_char_p, i]),
                ("ksim_pending", i, [p]), ("ksim_run", i, [p, u64, i]),
                ("ksim_cycles", u64, [p]), ("ksim_instructions", u64, [p]),
                ("ksim_sleep_cycles", u64, [p]), ("ksim_dropped", u64, [p]), ("ksim_run_ns", u64, [p]),
                ("ksim_marks", i, [p, ctypes.POINTER(_Mark), u64, i]), ("ksim_mark_count", u64, [p]),
                ("ksim_marks_lost", u64, [p])):
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args
        _lib = lib
    return _lib


class InProcessLink:
    """A pyserial-like port on an in-process simavr core (see the module doc).

    timeout: seconds `read` may spend running the core for the bytes asked for (wall clock, as
    pyserial's); 0 returns what has arrived without running it; None waits without limit."""

    def __init__(self, elf: Path | str, timeout: float | None = 0.05) -> None:
        self.elf = Path(elf)
        self.timeout = timeout
        self._lib = _library()
        self._core = self._lib.ksim_open(str(self.elf).encode())
        if not self._core:
            from kappa.host.emulator import EmulatorError

            raise EmulatorError(self._lib.ksim_error().decode(errors="replace"))
        self._buf = ctypes.create_string_buffer(65536)
        self.state = "running"   # "done" (sleep with interrupts off) or "crashed" end the core

    # -- pyserial's surface, as host.board uses it
    @property
    def is_open(self) -> bool:
        return self._core is not None

    @property
    def in_waiting(self) -> int:
        self._check_open()
        return self._lib.ksim_pending(self._core)

    def write(self, data: bytes) -> int:
        self._check_open()
        data = bytes(data)
        self._lib.ksim_write(self._core, data, len(data))
        return len(data)

    def flush(self) -> None:
        """Nothing to drain: written bytes wait in the core's queue until it runs."""

    def read(self, size: int = 1) -> bytes:
        """Up to `size` bytes, running the core (frame by frame) until they are there or the
        timeout has passed."""
        self._check_open()
        lib, core = self._lib, self._core
        if self.state != "running" and not lib.ksim_pending(core):
            from serial import SerialException

            raise SerialException(f"the emulated core has stopped ({self.state}) at cycle {self.cycles}")
        if lib.ksim_pending(core) < size and self.timeout != 0:
            deadline = None if self.timeout is None else time.monotonic() + self.timeout
            while lib.ksim_pending(core) < size:
                result = lib.ksim_run(core, RUN_CHUNK_CYCLES, FRAME_DELIMITER)
                if result in (KSIM_DONE, KSIM_CRASHED):
                    self.state = "done" if result == KSIM_DONE else "crashed"
                    break
                if deadline is not None and time.monotonic() >= deadline:
                    break
        n = lib.ksim_read(core, self._buf, min(size, len(self._buf)))
        return ctypes.string_at(self._buf, n)   # (.raw would copy all 64 KiB first)

    def reset_input_buffer(self) -> None:
        while self.in_waiting:
            self._lib.ksim_read(self._core, self._buf, len(self._buf))

    def close(self) -> None:
        if self._core is not None:
            self._lib.ksim_close(self._core)
            self._core = None

    def _check_open(self) -> None:
        if self._core is None:
            from serial import PortNotOpenError

            raise PortNotOpenError()

    # -- what the core has done
    def run_cycles(self, cycles: int) -> None:
        """Run the core `cycles` cycles whatever it sends (a boot, a pause)."""
        self._check_open()
        self._lib.ksim_run(self._core, int(cycles), -1)

    @property
    def cycles(self) -> int:
        """avr->cycle: emulated cycles since the core started (16e6 = 1 s)."""
        return self._lib.ksim_cycles(self._core)

    @property
    def instructions(self) -> int:
        """avr_run calls so far: instructions executed, plus one per sleep."""
        return self._lib.ksim_instructions(self._core)

    @property
    def sleep_cycles(self) -> int:
        """Cycles the firmware spent asleep (idle until an interrupt)."""
        return self._lib.ksim_sleep_cycles(self._core)

    @property
    def core_cpu_s(self) -> float:
        """Thread CPU time spent running the core (inside ksim_run) [s]."""
        return self._lib.ksim_run_ns(self._core) * 1e-9

    @property
    def dropped(self) -> int:
        """Firmware bytes lost because the host did not read them (a 64 KiB queue)."""
        return self._lib.ksim_dropped(self._core)

    # -- the harness board's surface (host.emulator.EmulatedBoard) that tests and benches read
    def records(self) -> list[tuple[int, int, int]]:
        """Every GPIOR0/1/2 write so far: (cycle, value, reg), as the harness's marker log."""
        self._check_open()
        total = self._lib.ksim_mark_count(self._core)
        chunk = (_Mark * 65536)()
        out: list[tuple[int, int, int]] = []
        while len(out) < total:
            n = self._lib.ksim_marks(self._core, chunk, len(out), len(chunk))
            if n <= 0:
                break
            out.extend((m.cycle, m.value, m.reg) for m in chunk[:n])
        return out

    def markers(self) -> list[tuple[int, int]]:
        """GPIOR0 writes (cycle, value) so far (host.emulator.EmulatedBoard.markers)."""
        return [(c, v) for c, v, reg in self.records() if reg == 0]

    def data(self) -> list[tuple[int, int, int]]:
        """GPIOR1/2 writes (cycle, value, reg) so far (host.emulator.EmulatedBoard.data)."""
        return [r for r in self.records() if r[2] != 0]

    @property
    def markers_lost(self) -> int:
        """Marker records not kept (beyond 4 Mi of them)."""
        return self._lib.ksim_marks_lost(self._core)

    pid = None   # no process of its own

    @property
    def alive(self) -> bool:
        return self._core is not None and self.state == "running"

    def stop(self) -> None:
        """What Transport.close calls on its board: the core ends with the link."""
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


def open_inprocess(elf: Path | str, timeout: float = 0.05):
    """A `host.transport.Transport` ("sim-inproc") on an in-process core running `elf`."""
    from kappa.host.transport import Transport

    link = InProcessLink(elf, timeout=timeout)
    return Transport("sim-inproc", link, board=link)   # board: markers() and data(), as the harness's
