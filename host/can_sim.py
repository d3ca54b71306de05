"""The CAN firmware built for the host, on a python-can bus: what `can:sim` and tests/test_can.py
talk to instead of a UNO with an MCP2515.

`firmware/host/` compiles the firmware's portable C with -DKAPPA_CAN=1 into a shared library:
app.c (dispatch), params.c (table, EEPROM image), control.c (tick, arming, telemetry), frame.c
and cobs.c (frame parser), can_link.c (chunking, loss detection), mcp2515.c (the driver), the
generated controller, and in place of the hal_*.c files hal_host.c plus mcp2515_model.c (a
register-level model of the MCP2515). `CanSimBoard` loads one private copy of that library per
board, boots it as main() does, and runs a thread that moves CAN frames between the model and
a python-can bus (default the in-process virtual bus), calls the INT-pin interrupt when the
model's INT pin is low, runs main-loop passes, and ticks the control timer in real time.

Not the board: the hardware seams are stubs (no encoder motion, PWM only recorded, no gyro,
EEPROM in RAM), and the MCP2515 is a model (an instant, acknowledging bus) written from the
data sheet. Fault injection: `drop()` loses CAN frames on the bus, `hold()` keeps the firmware
from servicing the chip (its two receive buffers then overflow), `set_ack(False)` takes the
listener away.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from kappa.codegen import paths
from kappa.codegen.errors import KappaError

__all__ = ["CanSimBoard", "CanSimError", "build_library", "LINK_STATS", "EEPROM_SIZE"]

HOST_FW_DIR = paths.FIRMWARE_DIR / "host"
DEFAULT_BUILD = paths.build_dir("can-host")
EEPROM_SIZE = 1024
RESET_POWER_ON, RESET_WATCHDOG = 0x01, 0x08
WATCHDOG_S = 0.12
#: can_link_stats_t field order (firmware/src/can_link.h)
LINK_STATS = ("rx_chunks", "rx_lost", "rx_bad", "rx_overflow", "chip_overflows", "tx_chunks", "tx_aborted")


class CanSimError(KappaError):
    """The host build of the CAN firmware could not be built or started."""


def build_library(build_dir: Path | None = None, *, node: int = 1, osc_hz: int = 16_000_000,
                  generated: Path | None = None) -> Path:
    """make -C firmware/host (under the build lock); returns the library's path."""
    from kappa.host.emulator import EmulatorError, run_make

    if shutil.which(os.environ.get("HOST_CC", "gcc")) is None:
        raise CanSimError("gcc not found: the CAN board simulation is C built for the host")
    if build_dir is None:
        build_dir = DEFAULT_BUILD if (node, osc_hz) == (1, 16_000_000) else \
            DEFAULT_BUILD.with_name(f"can-host-n{node}-{osc_hz // 1_000_000}mhz")
    args = [f"CAN_NODE={node}", f"CAN_OSC={osc_hz}"]
    if generated is not None:
        args.append(f"GENERATED={Path(generated).resolve()}")
    try:
        run_make(HOST_FW_DIR, *args, build_dir=Path(build_dir).resolve())
    except EmulatorError as exc:
        raise CanSimError(str(exc)) from None
    return Path(build_dir).resolve() / "libkappa_can.so"


def _load(path: Path) -> ctypes.CDLL:
    """A private instance of the library: a copy under a fresh name (dlopen shares one path)."""
    fd, copy = tempfile.mkstemp(prefix="kappa_can_", suffix=".so")
    os.close(fd)
    shutil.copyfile(path, copy)
    try:
        lib = ctypes.CDLL(copy, mode=os.RTLD_LOCAL)
    finally:
        os.unlink(copy)
    u8p, u32p = ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_uint32)
    sigs = {
        "kh_boot": ([ctypes.c_uint8], ctypes.c_int), "kh_poll": ([], ctypes.c_int),
        "kh_tick": ([], ctypes.c_int), "kh_irq": ([], ctypes.c_int), "kh_period_s": ([], ctypes.c_float),
        "kh_pwm": ([], ctypes.c_int), "kh_eeprom": ([], u8p),
        "kh_can_deliver": ([ctypes.c_uint32, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_char_p],
                           ctypes.c_int),
        "kh_can_take": ([u32p, u8p, u8p], ctypes.c_int), "kh_can_set_ack": ([ctypes.c_int], None),
        "kh_can_int": ([], ctypes.c_int), "kh_can_reg": ([ctypes.c_uint8], ctypes.c_uint8),
        "kh_spi_log": ([u8p, ctypes.c_int], ctypes.c_int), "kh_spi_log_clear": ([], None),
        "kh_violations": ([ctypes.c_char_p, ctypes.c_int], ctypes.c_int),
        "kh_link_stats": ([ctypes.POINTER(ctypes.c_uint16)], None), "kh_constants": ([u32p], ctypes.c_int),
    }
    for name, (args, res) in sigs.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    return lib


@dataclass
class _Drop:
    direction: str      # "to_host" or "to_board"
    skip: int           # matching frames to let through first
    count: int          # then matching frames to lose
    sof: bool | None    # match only frames that start (True) / continue (False) a protocol frame


class CanSimBoard:
    """One simulated board (see the module doc) on `interface`/`channel` (default: a fresh
    virtual channel). eeprom: a file kept in sync (read at start, written at stop), or bytes."""

    def __init__(self, channel: str | None = None, interface: str = "virtual", *, node: int = 1,
                 eeprom: Path | str | bytes | None = None, osc_hz: int = 16_000_000,
                 library: Path | None = None) -> None:
        self.interface = interface
        self.channel = channel or f"kappa-sim-{uuid.uuid4().hex[:8]}"
        self.node = node
        self.osc_hz = osc_hz
        self._library = library
        self._eeprom_file = Path(eeprom) if isinstance(eeprom, (str, Path)) else None
        if isinstance(eeprom, (bytes, bytearray)):
            self._eeprom_image = bytes(eeprom)
        elif self._eeprom_file is not None and self._eeprom_file.exists():
            self._eeprom_image = self._eeprom_file.read_bytes()
        else:
            self._eeprom_image = b"\xff" * EEPROM_SIZE
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._drops: list[_Drop] = []
        self._hold = False
        self.lib: ctypes.CDLL | None = None
        self.bus = None
        self.boot_status: int | None = None
        self.boots = 0
        self.dropped = {"to_host": 0, "to_board": 0}
        self.delivered = {"stored": 0, "filtered": 0, "overflow": 0}
        self.late_ticks = 0
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ life cycle
    @property
    def url(self) -> str:
        return f"can:{self.interface}:{self.channel}?node={self.node}"

    def load(self) -> "CanSimBoard":
        """Build (if needed), load and boot the firmware, without the bus: for inspection."""
        self._path = self._library or build_library(node=self.node, osc_hz=self.osc_hz)
        self._boot(RESET_POWER_ON)
        return self

    def start(self) -> "CanSimBoard":
        """load(), open the bus, and start the bridge thread."""
        import can

        self.load()
        try:
            self.bus = can.Bus(interface=self.interface, channel=self.channel)
        except (can.CanError, ValueError, OSError) as exc:
            raise CanSimError(f"cannot open {self.interface}:{self.channel}: {exc}") from None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"can-sim-{self.channel}", daemon=True)
        self._thread.start()
        return self

    def _boot(self, reset_cause: int) -> None:
        image = self._eeprom_image if self.lib is None else self.eeprom
        self.lib = _load(self._path)
        ctypes.memmove(self.lib.kh_eeprom(), image, EEPROM_SIZE)
        self.boot_status = self.lib.kh_boot(reset_cause)
        self.boots += 1
        self._period = float(self.lib.kh_period_s())
        self._next_tick = time.monotonic() + self._period
        self._hung_at: float | None = None

    def reboot(self, reset_cause: int = RESET_POWER_ON) -> None:
        """Power-cycle the board: a fresh firmware instance with the same EEPROM."""
        with self._lock:
            self._boot(reset_cause)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._eeprom_file is not None and self.lib is not None:
            tmp = self._eeprom_file.with_suffix(self._eeprom_file.suffix + ".tmp")
            tmp.write_bytes(self.eeprom)
            tmp.replace(self._eeprom_file)
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def __enter__(self) -> "CanSimBoard":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ faults
    def drop(self, direction: str = "to_host", count: int = 1, skip: int = 0, sof: bool | None = None) -> None:
        """Lose `count` CAN frames going `direction` ("to_host"/"to_board") after letting `skip`
        through; with `sof` only frames whose SOF bit is `sof` count (and are lost)."""
        if direction not in self.dropped:
            raise ValueError(f"direction is to_host or to_board, not {direction!r}")
        with self._lock:
            self._drops.append(_Drop(direction, skip, count, sof))

    def drops_pending(self) -> int:
        with self._lock:
            return sum(d.count for d in self._drops)

    def hold(self, on: bool = True) -> None:
        """While held the firmware neither runs its main loop nor takes the INT interrupt (as if
        stuck in a long interrupt); frames still reach the chip, which keeps two."""
        with self._lock:
            self._hold = on

    def set_ack(self, on: bool) -> None:
        with self._lock:
            self.lib.kh_can_set_ack(int(on))

    # ------------------------------------------------------------------ inspection
    @property
    def eeprom(self) -> bytes:
        with self._lock:
            return ctypes.string_at(self.lib.kh_eeprom(), EEPROM_SIZE)

    def link_stats(self) -> dict[str, int]:
        arr = (ctypes.c_uint16 * len(LINK_STATS))()
        with self._lock:
            self.lib.kh_link_stats(arr)
        return dict(zip(LINK_STATS, arr))

    def violations(self) -> tuple[int, str]:
        buf = ctypes.create_string_buffer(256)
        with self._lock:
            n = self.lib.kh_violations(buf, len(buf))
        return n, buf.value.decode()

    def spi_log(self) -> list[tuple[bytes, bytes]]:
        """SPI transactions since boot (or the last clear): (MOSI bytes, MISO bytes)."""
        buf = (ctypes.c_uint8 * 65536)()
        with self._lock:
            n = self.lib.kh_spi_log(buf, len(buf))
        raw = bytes(buf[:n])
        out, i = [], 0
        while i < len(raw):
            k = raw[i]
            out.append((raw[i + 1:i + 1 + k], raw[i + 1 + k:i + 1 + 2 * k]))
            i += 1 + 2 * k
        return out

    def register(self, addr: int) -> int:
        with self._lock:
            return self.lib.kh_can_reg(addr)

    def constants(self) -> dict[str, int]:
        arr = (ctypes.c_uint32 * 8)()
        with self._lock:
            self.lib.kh_constants(arr)
        return {"host_to_board_id": arr[0], "board_to_host_id": arr[1], "node": arr[2], "chunk": arr[3],
                "osc_hz": arr[4], "bitrate": arr[5], "cnf1": (arr[6] >> 16) & 0xFF, "cnf2": (arr[6] >> 8) & 0xFF,
                "cnf3": arr[6] & 0xFF, "tx_stuck_polls": arr[7]}

    # ------------------------------------------------------------------ the bridge
    def _dropping(self, direction: str, data: bytes) -> bool:
        for d in self._drops:
            if d.direction == direction and (d.sof is None or (bool(data[:1]) and bool(data[0] & 0x80)) == d.sof):
                if d.skip > 0:
                    d.skip -= 1
                    return False
                d.count -= 1
                if d.count <= 0:
                    self._drops.remove(d)
                self.dropped[direction] += 1
                return True
        return False

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:          # surfaced by tests through .error
            self.error = exc
            raise

    def _loop(self) -> None:
        import can

        pending: list = []
        out: list = []
        id_buf, dlc_buf, data_buf = ctypes.c_uint32(), ctypes.c_uint8(), (ctypes.c_uint8 * 8)()

        def service(lib) -> None:
            """Main-loop passes, then what the chip sent goes onto the out list."""
            if not self._hold:
                for _ in range(64):
                    r = lib.kh_poll()
                    if r <= 0:
                        break
                if r < 0 and self._hung_at is None:
                    self._hung_at = time.monotonic()
            while lib.kh_can_take(ctypes.byref(id_buf), ctypes.byref(dlc_buf), data_buf):
                data = bytes(data_buf[:dlc_buf.value])
                if not self._dropping("to_host", data):
                    out.append(can.Message(arbitration_id=id_buf.value, is_extended_id=id_buf.value > 0x7FF,
                                           data=data))

        while not self._stop.is_set():
            with self._lock:
                lib = self.lib
                for msg in pending:                                   # bus -> chip
                    data = bytes(msg.data)
                    if msg.is_error_frame or self._dropping("to_board", data):
                        continue
                    r = lib.kh_can_deliver(msg.arbitration_id, int(msg.is_extended_id),
                                           int(msg.is_remote_frame), msg.dlc, data.ljust(8, b"\0"))
                    self.delivered[{1: "stored", 0: "filtered", -1: "overflow"}[r]] += 1
                    if not self._hold:
                        lib.kh_irq()                                  # the INT-pin interrupt
                pending = []
                service(lib)
                now = time.monotonic()
                if not self._hold:                                    # the control timer, with
                    ticks = 0                                         # the main loop in between
                    while self._next_tick <= now:
                        lib.kh_tick()
                        service(lib)
                        self._next_tick += self._period
                        ticks += 1
                        if ticks > 50:                                # far behind: skip, counted
                            missed = int((now - self._next_tick) / self._period) + 1
                            self.late_ticks += missed
                            self._next_tick += missed * self._period
                            break
                if self._hung_at is not None and now - self._hung_at >= WATCHDOG_S:
                    self._boot(RESET_WATCHDOG)                        # the watchdog bites
                next_tick = self._next_tick
            for msg in out:
                self.bus.send(msg)
            out.clear()
            wait = max(0.0, min(next_tick - time.monotonic(), 0.002))
            msg = self.bus.recv(timeout=wait)
            while msg is not None:
                pending.append(msg)
                if len(pending) >= 16:
                    break
                msg = self.bus.recv(timeout=0.0)
