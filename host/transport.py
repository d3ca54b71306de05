"""Byte links to a board: a serial device, a pyserial URL, or the emulated board.

`open_transport(url)` accepts

- a device path (`/dev/ttyACM0`, `COM3`),
- any pyserial URL (`socket://host:port`, `loop://`, `rfc2217://...`),
- `sim`: start the simavr harness (host.emulator.EmulatedBoard) on the firmware ELF
  (default `build/firmware/kappa.elf`, built first if missing) and open its pty,
- `sim-inproc`: the same firmware on a simavr core inside this process, running in lockstep with
  the host's reads (host.transport_inproc: the fast PIL),
- `can:<interface>:<channel>` (`can:virtual:NAME`, `can:socketcan:vcan0`, `can:sim`): the same
  protocol over CAN through python-can (host.can_transport, firmware/PROTOCOL_CAN.md).

The result is a `Transport` holding the pyserial object; closing it also stops an emulated
board. Errors are `TransportError`, one line each.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import serial

from kappa.codegen.errors import KappaError

__all__ = ["Transport", "TransportError", "open_transport", "DEFAULT_BAUD"]

DEFAULT_BAUD = 115200


class TransportError(KappaError, OSError):
    """A link that cannot be opened or that failed."""


@dataclass
class Transport:
    """An open link: `serial` for the bytes; `board` is the EmulatedBoard behind "sim" (or None);
    `attached`: what else lives as long as the link (a plant on the emulated board's pins),
    closed after the board stops."""

    url: str
    serial: serial.SerialBase
    board: object | None = None
    attached: list = field(default_factory=list)

    def close(self) -> None:
        try:
            self.serial.close()
        finally:
            if self.board is not None:
                self.board.stop()
                self.board = None
            while self.attached:
                self.attached.pop().close()

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_transport(url: str, baudrate: int = DEFAULT_BAUD, timeout: float = 0.05, *,
                   elf: Path | str | None = None, eeprom: Path | str | None = None,
                   realtime: bool = False, extra_args: tuple[str, ...] = ()) -> Transport:
    """Open `url` (see the module doc). elf, eeprom, realtime, extra_args apply to "sim" only."""
    if url == "sim":
        return _open_sim(baudrate, timeout, elf, eeprom, realtime, extra_args)
    if url == "sim-inproc":
        return _open_inprocess(timeout, elf, eeprom, realtime, extra_args)
    if url.startswith("can:"):                       # CAN: python-can is imported only here
        from kappa.host.can_transport import open_can

        return open_can(url, timeout, eeprom=eeprom)
    try:
        if "://" in url:
            ser = serial.serial_for_url(url, baudrate=baudrate, timeout=timeout)
        else:
            if not os.path.exists(url):
                raise TransportError(f"no serial port {url}: is the board plugged in?")
            ser = serial.Serial(url, baudrate=baudrate, timeout=timeout)
    except (serial.SerialException, ValueError) as exc:
        raise TransportError(f"cannot open {url}: {exc}") from None
    return Transport(url, ser)


def _open_inprocess(timeout, elf, eeprom, realtime, extra_args) -> Transport:
    from kappa.host import firmware
    from kappa.host.emulator import EmulatorError
    from kappa.host.transport_inproc import open_inprocess

    if eeprom or realtime or extra_args:
        raise TransportError("sim-inproc runs the firmware alone, in lockstep with the host: no EEPROM file,"
                             " real time or harness options (use sim)")
    try:
        return open_inprocess(Path(elf) if elf is not None else firmware.default_elf(), timeout=timeout)
    except (EmulatorError, OSError) as exc:
        raise TransportError(f"cannot start the in-process emulated board: {exc}") from None


def _open_sim(baudrate, timeout, elf, eeprom, realtime, extra_args) -> Transport:
    from kappa.host import firmware
    from kappa.host.emulator import EmulatedBoard, EmulatorError

    if elf is None:
        from kappa.host.progress import step

        with step("kappa", "building the emulated board's firmware (avr-gcc)"):
            elf = firmware.default_elf()
    elf = Path(elf)
    try:
        board = EmulatedBoard(elf, realtime=realtime, eeprom=Path(eeprom) if eeprom else None,
                              extra_args=extra_args).start()
    except EmulatorError as exc:
        raise TransportError(f"cannot start the emulated board: {exc}") from None
    try:
        ser = serial.Serial(board.port, baudrate=baudrate, timeout=timeout)
    except serial.SerialException as exc:
        board.stop()
        raise TransportError(f"cannot open the emulated board's pty: {exc}") from None
    return Transport("sim", ser, board)
