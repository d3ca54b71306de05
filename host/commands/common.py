"""Argument helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import json
import sys

from codegen.specs import DEFAULT_SPEC


def add_spec_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spec", default=DEFAULT_SPEC, help="built-in spec name or path to a spec .py file")


def add_numeric_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """--numeric float|fixed: the float32 controller (default) or the fixed-point one."""
    parser.add_argument("--numeric", default="float", choices=("float", "fixed"), help=help_text)


def print_json(obj: object) -> None:
    """Exactly one JSON object on stdout."""
    json.dump(obj, sys.stdout, indent=None, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


#: EEPROM image of the emulated board (`--port sim`), kept between commands like a real board's.
SIM_EEPROM = "build/emulator/eeprom.bin"


def add_port_arguments(parser: argparse.ArgumentParser) -> None:
    """The transport flags every board command shares."""
    parser.add_argument("--port", required=True,
                        help="serial device, pyserial URL (socket://, loop://), can:INTERFACE:CHANNEL,"
                             " or 'sim' for the emulated board")
    parser.add_argument("--baud", type=int, default=115200, help="serial baud rate")
    parser.add_argument("--manifest", help="kappa_manifest.json of the firmware (default: firmware/generated)")
    parser.add_argument("--eeprom", default=SIM_EEPROM, help="with --port sim: the emulated EEPROM file")
    add_numeric_argument(parser, "with --port sim: the emulated board runs the float32 (default) or the"
                                 " fixed-point firmware (kappa build --numeric fixed)")


def open_board(args: argparse.Namespace, realtime: bool = False):
    """Open the link, say HELLO and refuse a board built for another spec than the manifest's."""
    from pathlib import Path

    from codegen.errors import KappaError
    from host.board import Board, load_manifest

    try:
        manifest = load_manifest(args.manifest)
    except (OSError, ValueError) as exc:
        raise KappaError(f"cannot read the manifest {args.manifest}: {exc}") from None
    kwargs = {}
    numeric = args.numeric  # add_port_arguments gives every board command --numeric
    if numeric != "float" and args.port != "sim":
        raise KappaError(f"--numeric {numeric} chooses the emulated board's firmware: it takes --port sim"
                         " (a real board runs what was flashed: kappa flash --numeric fixed)")
    if args.port == "sim":
        Path(args.eeprom).parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"eeprom": args.eeprom, "realtime": realtime}
        if numeric != "float":
            from host import firmware

            kwargs["elf"] = firmware.build(numeric=numeric).elf
    elif args.port.startswith("can:sim"):
        Path(args.eeprom).parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"eeprom": args.eeprom}
    board = Board.open(args.port, manifest, baudrate=args.baud, **kwargs)
    try:
        board.check(manifest)
    except BaseException:
        board.close()
        raise
    return board
