"""`kappa serve`: keep one emulated board running, reachable at socket://127.0.0.1:PORT.

Every `--port sim` command boots a fresh emulated board; a real board on a desk keeps running
between commands (its parameters, armed or not, its uptime). `kappa serve` gives the emulated
board that life: the same firmware ELF, in real time, its UART on a TCP port, so

    kappa serve --plant &
    kappa param set prediction_time 0.1 --port socket://127.0.0.1:5760
    kappa telemetry capture --arm --duration 5 --out run.csv --port socket://127.0.0.1:5760

talk to one board, as they would over /dev/ttyACM0. One client at a time (the harness serves
the next when the previous one closes; one that connects meanwhile is closed at once). Ctrl-C,
SIGTERM or --duration stops it; the EEPROM image is written back then.

With --bootloader the board is an UNO as shipped, optiboot in its boot section (built from Debian's
arduino-core-avr, host.emulator.bootloader_hex): every client that connects resets it into the
bootloader, as opening a UNO's port does (DTR), and optiboot waits 1 s for avrdude before it starts
the firmware, so

    kappa serve --bootloader &
    kappa flash --port socket://127.0.0.1:5760
    pio run -e uno -t upload --upload-port net:127.0.0.1:5760

write new firmware into it, which it then runs (and keeps while it serves). The firmware it starts
with is the one --spec and --numeric choose, as without the bootloader.
"""

from __future__ import annotations

import argparse
import signal
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from kappa.host.commands.common import check_eeprom, number, read_manifest
from kappa.host.commands.emulated import add_emulated_board_arguments, check_plant_options, emulated_firmware, pin_plant_for

DEFAULT_TCP_PORT = 5760


def register(sub) -> None:
    parser = sub.add_parser("serve", help="keep an emulated board running on a TCP port (--port socket://...)",
                            description=__doc__.splitlines()[0])
    parser.add_argument("--tcp", type=number(0, 65535, integer=True), default=DEFAULT_TCP_PORT,
                        help=f"TCP port on 127.0.0.1 (default {DEFAULT_TCP_PORT}; 0: any free port, printed)")
    parser.add_argument("--duration", type=number(0, open_min=True, unit="s"), default=None,
                        help="stop after this many seconds (default: until Ctrl-C)")
    parser.add_argument("--bootloader", action="store_true",
                        help="optiboot in the boot section: each connection resets the board into it, as"
                             " opening a UNO's port does, so kappa flash and pio run -t upload can write it")
    add_emulated_board_arguments(parser)
    parser.set_defaults(func=run)


@contextmanager
def stop_on_signals():
    """An Event set by Ctrl-C (SIGINT) or SIGTERM while inside: the handlers are installed
    explicitly, since a process started with SIGINT ignored (as under some test runners and
    nohup) would not see Ctrl-C as KeyboardInterrupt."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(args: argparse.Namespace) -> int:
    from kappa.codegen.errors import KappaError
    from kappa.host import firmware
    from kappa.host.emulator import EmulatedBoard, EmulatorError, bootloader_hex

    check_plant_options(args)
    if not 0 <= args.tcp <= 65535:
        raise KappaError(f"--tcp {args.tcp}: a TCP port is 0..65535")
    elf, manifest_path = emulated_firmware(args)
    manifest = read_manifest(manifest_path)
    plant = pin_plant_for(args.spec, manifest, args) if args.plant else None
    check_eeprom(args.eeprom)
    try:
        bootloader = bootloader_hex() if args.bootloader else None
    except EmulatorError as exc:
        raise KappaError(f"--bootloader: {exc}") from None
    board = EmulatedBoard(elf or firmware.default_elf(), realtime=True, eeprom=Path(args.eeprom),
                          extra_args=plant.harness_args if plant else (), tcp_port=args.tcp,
                          bootloader=bootloader)
    try:
        try:
            board.start()
        except EmulatorError as exc:  # the harness's own last word says why (a port in use, ...)
            why = [line for line in str(exc).splitlines() if line.startswith("kappa-simavr:")] or [str(exc)]
            raise KappaError(f"cannot start the emulated board on 127.0.0.1:{args.tcp}: {why[-1].strip()}") from None
        if plant is not None:
            plant.start()
        on_pins = "the plant on its pins" if plant else "nothing on its pins"
        if args.bootloader:
            on_pins += "; optiboot: each connection resets it into the bootloader"
        deadline = None if args.duration is None else time.monotonic() + args.duration
        with stop_on_signals() as stop:  # before the line that tells a client the board is up
            print(f"kappa serve: the emulated board ({manifest['spec']['name']}, {args.numeric}, {on_pins}) is on"
                  f" {board.port}; Ctrl-C stops it", flush=True)
            while board.alive and not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                if plant is not None and plant.error is not None:  # the board would wait on it forever
                    raise KappaError(f"the plant on the pins failed: {plant.error!r}")
                stop.wait(0.1)
        if not board.alive:
            raise KappaError("the emulated board stopped by itself")
        print("kappa serve: stopped", flush=True)
    finally:
        board.stop()
        if plant is not None:
            plant.close()
    return 0
