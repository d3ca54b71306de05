"""`kappa flash --port PORT`: write the firmware to an Arduino UNO with avrdude, through its bootloader.

    avrdude -c arduino -p m328p -P PORT -b 115200 -D -U flash:w:build/firmware/kappa.hex:i

(`pio run -e uno -t upload --upload-port PORT` runs the same programmer, part, baud rate and image.)
The port is always explicit (avrdude without -P probes /dev/ttyS0 for a minute); `socket://HOST:PORT`
(an emulated board: `kappa serve --bootloader`) is avrdude's `net:HOST:PORT`. The HEX is built first
unless `--hex` names one. Then the board is asked what it booted: opening a UNO's port resets it
(DTR), the bootloader starts the new firmware and its boot HELLO names the spec; a flashed build's
spec hash must be the one in that HELLO. No board, no avrdude, or a board that does not boot the
firmware gives one line on stderr and a non-zero exit.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from kappa.codegen.errors import KappaError
from kappa.host.commands.common import add_numeric_argument, add_spec_argument

BOOTLOADER_BAUD = 115200   # the UNO's optiboot
#: optiboot waits 1 s for avrdude after a reset, then the firmware boots and sends its HELLO
BOOT_HELLO_TIMEOUT_S = 3.0


class FlashError(KappaError):
    """avrdude is missing or could not program the board, or the board did not boot the image."""


def register(sub) -> None:
    parser = sub.add_parser("flash", help="write the firmware to an Arduino UNO (avrdude)")
    parser.add_argument("--port", required=True,
                        help="serial port of the UNO, e.g. /dev/ttyACM0 (or socket://127.0.0.1:PORT: kappa serve --bootloader)")
    parser.add_argument("--hex", type=Path, help="Intel HEX to write (default: build it)")
    add_spec_argument(parser)
    add_numeric_argument(parser, "with no --hex: build the float32 (default) or the fixed-point controller")
    parser.add_argument("--dry-run", action="store_true", help="print the avrdude command only")
    parser.add_argument("--no-check", action="store_true",
                        help="do not wait for the board's HELLO after writing (firmware that is not kappa's)")
    parser.set_defaults(func=run)


def avrdude_port(port: str) -> str:
    """avrdude's name for `port`: pyserial's socket://HOST:PORT is avrdude's net:HOST:PORT."""
    return "net:" + port[len("socket://"):] if port.startswith("socket://") else port


def avrdude_command(port: str, hex_path: Path) -> list[str]:
    return ["avrdude", "-c", "arduino", "-p", "m328p", "-P", avrdude_port(port), "-b", str(BOOTLOADER_BAUD), "-D",
            "-U", f"flash:w:{hex_path}:i"]


def booted_hello(port: str, timeout_s: float = BOOT_HELLO_TIMEOUT_S):
    """The HELLO of the firmware the board runs after the upload: its boot HELLO when opening the
    port resets it (a UNO's DTR, the emulated board's bootloader mode), else the answer to a HELLO
    request (a board whose auto-reset is off). None if the board says nothing."""
    from kappa.host.board import BOOT_HELLO, Board, BoardTimeout, Hello
    from kappa.host.transport import DEFAULT_BAUD, open_transport

    url = "socket://" + port[len("net:"):] if port.startswith("net:") else port
    with Board(open_transport(url, baudrate=DEFAULT_BAUD), None, timeout=timeout_s) as board:
        try:
            return Hello.from_frame(board.wait("hello", lambda f: f["request_seq"] == BOOT_HELLO))
        except BoardTimeout:
            pass
        try:
            return board.hello()
        except BoardTimeout:
            return None


def run(args: argparse.Namespace) -> int:
    from kappa.codegen.specs import DEFAULT_SPEC

    manifest = None
    if args.hex is None:
        from kappa.host import firmware

        built = firmware.build(spec=None if args.spec == DEFAULT_SPEC else args.spec, numeric=args.numeric)
        hex_path = built.hex
        manifest = json.loads((built.generated / "kappa_manifest.json").read_text())
    else:
        hex_path = args.hex
        if not hex_path.is_file():
            raise FlashError(f"no HEX file {hex_path}")
    cmd = avrdude_command(args.port, hex_path)
    if args.dry_run:
        print(" ".join(cmd))
        return 0
    if shutil.which("avrdude") is None:
        raise FlashError("avrdude not found; install it: apt-get install -y avrdude")
    if "://" not in args.port and ":" not in args.port and not os.path.exists(args.port):
        raise FlashError(f"no board at {args.port}: the port does not exist (is the UNO plugged in?)")
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        lines = [ln.strip() for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
        reason = next((ln for ln in lines if "error" in ln.lower() or "cannot" in ln.lower()),
                      lines[-1] if lines else f"exit code {proc.returncode}")
        raise FlashError(f"avrdude could not program the board at {args.port}: {reason}")
    print(f"flashed {hex_path} to {args.port} (written and verified by avrdude)", file=sys.stderr)
    if args.no_check:
        return 0
    hello = booted_hello(args.port)
    if hello is None:
        raise FlashError(f"the board at {args.port} took the image but sent no HELLO within"
                         f" {BOOT_HELLO_TIMEOUT_S:g} s of the port opening: is it kappa firmware at 115200 baud?"
                         " (--no-check for other firmware)")
    want = manifest["spec"]["hash32"] if manifest else None
    if want is not None and hello.spec_hash != want:
        raise FlashError(f"the board booted spec {hello.spec_name!r} (hash 0x{hello.spec_hash:08X}), not the"
                         f" flashed {manifest['spec']['name']!r} (hash 0x{want:08X})")
    print(f"the board booted it: spec {hello.spec_name} (hash 0x{hello.spec_hash:08X}), {hello.numeric}", file=sys.stderr)
    return 0
