"""Argument helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import json
import sys

from kappa.codegen.specs import DEFAULT_SPEC
from kappa.host.commands.emulated import add_emulated_board_arguments, check_plant_options, emulated_firmware, pin_plant_for


def add_spec_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spec", default=DEFAULT_SPEC, help="built-in spec name or path to a spec .py file")


def add_numeric_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """--numeric float|fixed: the float32 controller (default) or the fixed-point one."""
    from kappa.codegen.backends import DEFAULT_NUMERIC, NUMERICS

    parser.add_argument("--numeric", default=DEFAULT_NUMERIC, choices=NUMERICS, help=help_text)


def print_json(obj: object) -> None:
    """Exactly one JSON object on stdout."""
    json.dump(obj, sys.stdout, indent=None, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def add_port_arguments(parser: argparse.ArgumentParser) -> None:
    """The transport flags every board command shares."""
    parser.add_argument("--port", required=True,
                        help="serial device, pyserial URL (socket://, loop://), can:INTERFACE:CHANNEL,"
                             " or 'sim' for the emulated board")
    parser.add_argument("--baud", type=int, default=115200, help="serial baud rate")
    parser.add_argument("--manifest", help="kappa_manifest.json of the firmware (default: firmware/generated,"
                                           " or with --port sim --spec that build's)")
    add_emulated_board_arguments(parser, "with --port sim: ")


def read_manifest(path) -> dict:
    from kappa.codegen.errors import KappaError
    from kappa.host.board import load_manifest

    try:
        return load_manifest(path)
    except (OSError, ValueError) as exc:
        raise KappaError(f"cannot read the manifest {path}: {exc}") from None


def open_board(args: argparse.Namespace, realtime: bool = False):
    """Open the link, say HELLO and refuse a board built for another spec than the manifest's.

    With --port sim, --numeric, --spec and --plant choose the emulated board: its firmware (built
    first when it is not the default) and what is on its pins."""
    from pathlib import Path

    from kappa.codegen.errors import KappaError
    from kappa.host.board import Board

    numeric, spec_name = args.numeric, args.spec  # add_port_arguments gives every board command both
    check_plant_options(args)
    if args.port != "sim":
        if numeric != "float":
            raise KappaError(f"--numeric {numeric} chooses the emulated board's firmware: it takes --port sim"
                             " (a real board runs what was flashed: kappa flash --numeric fixed)")
        if spec_name != DEFAULT_SPEC:
            raise KappaError(f"--spec {spec_name} chooses the emulated board's firmware: it takes --port sim"
                             " (a real board runs what was flashed: kappa flash --spec; give its --manifest)")
        if args.plant:
            raise KappaError("--plant puts a simulated plant on the emulated board's pins: it takes --port sim")
    kwargs, manifest_path, plant = {}, args.manifest, None
    if args.port == "sim":
        Path(args.eeprom).parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"eeprom": args.eeprom, "realtime": realtime}
        elf, manifest_path = emulated_firmware(args)
        if elf is not None:
            kwargs["elf"] = elf
    elif args.port.startswith("can:sim"):
        Path(args.eeprom).parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"eeprom": args.eeprom}
    manifest = read_manifest(manifest_path)
    if args.plant:
        plant = pin_plant_for(spec_name, manifest, args)
        kwargs["extra_args"] = plant.harness_args
    try:
        board = Board.open(args.port, manifest, baudrate=args.baud, **kwargs)
    except BaseException:
        if plant is not None:
            plant.close()
        raise
    if plant is not None:
        board.transport.attached.append(plant.start())
    try:
        board.check(manifest)
    except BaseException:
        board.close()
        raise
    return board
