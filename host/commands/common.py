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
    parser.add_argument("--plant", action="store_true",
                        help="with --port sim: the spec's nominal plant on the board's pins (DC motor with the"
                             " protocol's default motor parameters, quadrature encoder, MPU-6050), simulated in"
                             " lockstep from the first drive; without it nothing is connected and the encoder"
                             " stays at 0")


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
    if args.plant and args.port != "sim":
        raise KappaError("--plant puts a simulated plant on the emulated board's pins: it takes --port sim")
    plant = None
    if args.port == "sim":
        Path(args.eeprom).parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"eeprom": args.eeprom, "realtime": realtime}
        if numeric != "float":
            from host import firmware

            kwargs["elf"] = firmware.build(numeric=numeric).elf
        if args.plant:
            plant = pin_plant_for(manifest)
            kwargs["extra_args"] = plant.harness_args
    elif args.port.startswith("can:sim"):
        Path(args.eeprom).parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"eeprom": args.eeprom}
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


def pin_plant_for(manifest: dict):
    """A PinPlant of the manifest's spec (built-in specs only: a board's manifest names its spec,
    and the plant must be the one the firmware was generated for, hash and all)."""
    from codegen.errors import KappaError
    from codegen.specs import BUILTIN_SPECS, load_spec
    from host.pins import PinPlant

    name = manifest["spec"]["name"]
    if name not in BUILTIN_SPECS:
        raise KappaError(f"--plant: the manifest's spec {name!r} is not a built-in spec ({', '.join(BUILTIN_SPECS)})")
    spec = load_spec(name)
    if spec.hash != manifest["spec"]["hash"]:
        raise KappaError(f"--plant: the built-in spec {name!r} has hash {spec.hash[:12]}, the manifest"
                         f" {manifest['spec']['hash'][:12]}: regenerate (kappa generate)")
    return PinPlant(spec, gyro=True, record=False)
