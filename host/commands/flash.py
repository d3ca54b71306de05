"""`kappa flash --port PORT`: write the firmware to an Arduino UNO with avrdude.

    avrdude -c arduino -p m328p -P PORT -b 115200 -D -U flash:w:build/firmware/kappa.hex:i

The port is always explicit (avrdude without -P probes /dev/ttyS0 for a minute). The HEX is
built first unless `--hex` names one. No board or no avrdude gives one line on stderr and a
non-zero exit.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from kappa.codegen.errors import KappaError
from kappa.host.commands.common import add_numeric_argument, add_spec_argument

BOOTLOADER_BAUD = 115200   # the UNO's optiboot


class FlashError(KappaError):
    """avrdude is missing or could not program the board."""


def register(sub) -> None:
    parser = sub.add_parser("flash", help="write the firmware to an Arduino UNO (avrdude)")
    parser.add_argument("--port", required=True, help="serial port of the UNO, e.g. /dev/ttyACM0")
    parser.add_argument("--hex", type=Path, help="Intel HEX to write (default: build it)")
    add_spec_argument(parser)
    add_numeric_argument(parser, "with no --hex: build the float32 (default) or the fixed-point controller")
    parser.add_argument("--dry-run", action="store_true", help="print the avrdude command only")
    parser.set_defaults(func=run)


def avrdude_command(port: str, hex_path: Path) -> list[str]:
    return ["avrdude", "-c", "arduino", "-p", "m328p", "-P", port, "-b", str(BOOTLOADER_BAUD), "-D",
            "-U", f"flash:w:{hex_path}:i"]


def run(args: argparse.Namespace) -> int:
    from kappa.codegen.specs import DEFAULT_SPEC

    if args.hex is None:
        from kappa.host import firmware

        hex_path = firmware.build(spec=None if args.spec == DEFAULT_SPEC else args.spec, numeric=args.numeric).hex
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
    print(f"flashed {hex_path} to {args.port}", file=sys.stderr)
    return 0
