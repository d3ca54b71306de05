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
    parser.add_argument("--manifest", help="kappa_manifest.json of the firmware (default: firmware/generated,"
                                           " or with --port sim --spec that build's)")
    add_emulated_board_arguments(parser, "with --port sim: ")


def add_emulated_board_arguments(parser: argparse.ArgumentParser, prefix: str = "") -> None:
    """What an emulated board runs and has on its pins (`--port sim`, `kappa serve`)."""
    parser.add_argument("--eeprom", default=SIM_EEPROM, help=f"{prefix}the emulated EEPROM file")
    add_numeric_argument(parser, f"{prefix}the emulated board runs the float32 (default) or the"
                                 " fixed-point firmware (kappa build --numeric fixed)")
    parser.add_argument("--spec", default=DEFAULT_SPEC,
                        help=f"{prefix}the emulated board runs firmware built for this spec (built-in"
                             " name or .py path; built first, as kappa build --spec does)")
    parser.add_argument("--plant", action="store_true",
                        help=f"{prefix}the spec's nominal plant on the board's pins (DC motor with the"
                             " protocol's default motor parameters, quadrature encoder, MPU-6050), simulated in"
                             " lockstep from the first drive; without it nothing is connected and the encoder"
                             " stays at 0")
    parser.add_argument("--plant-scale", action="append", default=[], metavar="NAME=FACTOR",
                        help="with --plant: a physical parameter of the plant off the controller's model by this"
                             " factor (repeatable; the lever arm's 20 %% arm error of figs. 10-13: r1=1.2 r2=1.2)")
    parser.add_argument("--plant-disturbance", type=float, nargs=2, default=None, metavar=("AMPLITUDE", "OMEGA"),
                        help="with --plant: add d = AMPLITUDE sin(OMEGA t) to the plant's acceleration"
                             " (figs. 10-13: 0.3 0.5)")


def emulated_firmware(args: argparse.Namespace):
    """(ELF or None for the default build, manifest path or None for the default) of the
    emulated board `args` asks for (--numeric, --spec, --manifest)."""
    from host import firmware

    manifest_path, elf = getattr(args, "manifest", None), None
    if args.numeric != "float" or args.spec != DEFAULT_SPEC:
        build = firmware.build(spec=None if args.spec == DEFAULT_SPEC else args.spec, numeric=args.numeric)
        elf = build.elf
        manifest_path = manifest_path or build.generated / "kappa_manifest.json"
    return elf, manifest_path


def read_manifest(path) -> dict:
    from codegen.errors import KappaError
    from host.board import load_manifest

    try:
        return load_manifest(path)
    except (OSError, ValueError) as exc:
        raise KappaError(f"cannot read the manifest {path}: {exc}") from None


def open_board(args: argparse.Namespace, realtime: bool = False):
    """Open the link, say HELLO and refuse a board built for another spec than the manifest's.

    With --port sim, --numeric, --spec and --plant choose the emulated board: its firmware (built
    first when it is not the default) and what is on its pins."""
    from pathlib import Path

    from codegen.errors import KappaError
    from host.board import Board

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


def check_plant_options(args: argparse.Namespace) -> None:
    from codegen.errors import KappaError

    if (args.plant_scale or args.plant_disturbance) and not args.plant:
        raise KappaError("--plant-scale and --plant-disturbance describe the plant of --plant: add --plant")


def pin_plant_for(spec_name: str, manifest: dict, args: argparse.Namespace | None = None):
    """A PinPlant of the spec, which must be the one the board's manifest was generated from;
    with --plant-scale and --plant-disturbance from `args`, the true plant differs from the model."""
    from codegen.errors import KappaError
    from codegen.specs import load_spec
    from host.pins import PinPlant
    from sim.disturbances import NoDisturbance, Sinusoid
    from sim.plant import PlantModel

    spec = load_spec(spec_name)
    if spec.hash != manifest["spec"]["hash"]:
        raise KappaError(f"--plant: spec {spec.name!r} (hash {spec.hash[:12]}) is not the one the manifest was"
                         f" generated from ({manifest['spec']['name']!r}, hash {manifest['spec']['hash'][:12]});"
                         " give --spec")
    scale = {}
    for item in getattr(args, "plant_scale", None) or []:
        name, sep, factor = item.partition("=")
        try:
            scale[name] = float(factor)
        except ValueError:
            sep = ""
        if not sep or not name:
            raise KappaError(f"--plant-scale {item!r}: NAME=FACTOR, for instance r1=1.2")
    wave = getattr(args, "plant_disturbance", None)
    return PinPlant(spec, plant=PlantModel(spec, scale), gyro=True, record=False,
                    disturbance=Sinusoid(*wave) if wave else NoDisturbance())
