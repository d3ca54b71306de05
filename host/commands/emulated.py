"""The emulated board's choices, shared by `--port sim` (host.commands.common) and `kappa serve`:
which firmware it runs (--numeric, --spec) and what is on its pins (--plant and its options)."""

from __future__ import annotations

import argparse

from kappa.codegen import paths
from kappa.codegen.specs import DEFAULT_SPEC

#: EEPROM image of the emulated board (`--port sim`), kept between commands like a real board's.
SIM_EEPROM = str(paths.build_dir("emulator", "eeprom.bin"))


def add_emulated_board_arguments(parser: argparse.ArgumentParser, prefix: str = "") -> None:
    """What an emulated board runs and has on its pins (`--port sim`, `kappa serve`)."""
    from kappa.host.commands.common import add_numeric_argument  # common imports this module

    parser.add_argument("--eeprom", default=SIM_EEPROM, help=f"{prefix}the emulated EEPROM file")
    add_numeric_argument(parser, f"{prefix}the emulated board runs the float32 (default) or the"
                                 " fixed-point firmware (kappa build --numeric fixed)")
    parser.add_argument("--spec", default=DEFAULT_SPEC,
                        help=f"{prefix}the emulated board runs firmware built for this spec (built-in"
                             " name or .py path; built first, as kappa build --spec does)")
    parser.add_argument("--plant", action="store_true",
                        help=f"{prefix}the spec's nominal plant on the board's pins (DC motor following the"
                             " board's motor_* parameters, quadrature encoder, MPU-6050), simulated in"
                             " lockstep from the first drive; without it nothing is connected and the encoder"
                             " stays at 0")
    parser.add_argument("--plant-scale", action="append", default=[], metavar="NAME=FACTOR",
                        help="with --plant: a physical parameter of the plant off the controller's model by this"
                             " factor (repeatable; the lever arm's 20 %% arm error of figs. 10-13: r1=1.2 r2=1.2)")
    from kappa.host.commands.common import finite

    parser.add_argument("--plant-disturbance", type=finite, nargs=2, default=None, metavar=("AMPLITUDE", "OMEGA"),
                        help="with --plant: add d = AMPLITUDE sin(OMEGA t) to the plant's acceleration"
                             " (figs. 10-13: 0.3 0.5)")


def emulated_firmware(args: argparse.Namespace):
    """(ELF or None for the default build, manifest path or None for the default) of the
    emulated board `args` asks for (--numeric, --spec, --manifest)."""
    from kappa.host import firmware

    from kappa.host.progress import step

    manifest_path, elf = getattr(args, "manifest", None), None
    if args.numeric != "float" or args.spec != DEFAULT_SPEC:
        with step(f"kappa {getattr(args, 'command', '')}".strip(), f"building the emulated board's firmware ({args.spec}, {args.numeric})"):
            build = firmware.build(spec=None if args.spec == DEFAULT_SPEC else args.spec, numeric=args.numeric)
        elf = build.elf
        manifest_path = manifest_path or build.generated / "kappa_manifest.json"
    return elf, manifest_path


def check_plant_options(args: argparse.Namespace) -> None:
    from kappa.host.commands.common import UsageError

    if (args.plant_scale or args.plant_disturbance) and not args.plant:
        raise UsageError("--plant-scale and --plant-disturbance describe the plant of --plant: add --plant")


def pin_plant_for(spec_name: str, manifest: dict, args: argparse.Namespace | None = None):
    """A PinPlant of the spec, which must be the one the board's manifest was generated from;
    with --plant-scale and --plant-disturbance from `args`, the true plant differs from the model."""
    from kappa.codegen.specs import load_spec
    from kappa.host.commands.common import UsageError
    from kappa.host.pins import PinPlant
    from kappa.sim.disturbances import NoDisturbance, Sinusoid
    from kappa.sim.plant import PlantModel

    spec = load_spec(spec_name)
    if spec.hash != manifest["spec"]["hash"]:
        raise UsageError(f"--plant: spec {spec.name!r} (hash {spec.hash[:12]}) is not the one the manifest was"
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
            raise UsageError(f"--plant-scale {item!r}: NAME=FACTOR, for instance r1=1.2")
        if not 0.0 < scale[name] < 100.0:
            raise UsageError(f"--plant-scale {item!r}: the factor must be in (0, 100)")
    wave = getattr(args, "plant_disturbance", None)
    return PinPlant(spec, plant=PlantModel(spec, scale), gyro=True, record=False,
                    disturbance=Sinusoid(*wave) if wave else NoDisturbance())
