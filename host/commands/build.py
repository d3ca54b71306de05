"""`kappa build`: build the UNO firmware (firmware/Makefile: avr-gcc, avr-objcopy, avr-size).

The default spec builds against the committed firmware/generated; `--spec` (or non-default
controller options, or `--numeric fixed`) generates the controller C first. Prints the ELF/HEX
paths and the flash and static RAM use (`--json`: one object).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kappa.host.commands.common import (add_numeric_argument, add_params_argument, add_spec_argument, print_json,
                                        spec_with_params)


def register(sub) -> None:
    parser = sub.add_parser("build", help="build the firmware for the Arduino UNO (avr-gcc)")
    add_spec_argument(parser)
    add_params_argument(parser)
    parser.add_argument("--baud", type=int, default=115200, choices=(115200, 1000000),
                        help="UART baud rate of the firmware (default 115200)")
    add_numeric_argument(parser, "the float32 controller (default) or the fixed-point one, generated"
                                 " with its proven error bound (make NUMERIC=fixed)")
    parser.add_argument("--out", type=Path, help="build directory (default build/firmware[-variant])")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kappa.codegen.specs import DEFAULT_SPEC
    from kappa.host import firmware

    from kappa.host.outputs import check_destination
    from kappa.host.progress import step

    if args.out is not None:
        check_destination(args.out, "--out", "dir")
    spec = None if args.spec == DEFAULT_SPEC else args.spec
    generated = out = None
    if args.params is not None:   # the spec with the file's values: its own generated C and build folder
        with_values = spec_with_params(args.spec, args.params)
        out = Path(args.out) if args.out is not None else firmware.default_build_dir(
            args.spec, None, args.baud, args.numeric).with_name(f"firmware-{with_values.name}-{with_values.hash32:08x}")
        from kappa.codegen.controller import ControllerOptions

        generated = firmware.generate_into(with_values, ControllerOptions(), args.numeric, out / "generated")
    with step("kappa build", f"building the firmware ({args.spec}, {args.numeric}, avr-gcc)"):
        result = firmware.build(out or args.out, spec=spec, baud=args.baud, numeric=args.numeric, generated=generated)
    if args.json:
        print_json(result.to_json())
        return 0
    print(f"firmware: {result.hex}", file=sys.stderr)
    print(f"  elf {result.elf}\n  generated code from {result.generated}")
    print(f"  flash {result.flash_bytes} B of {firmware.FLASH_BYTES} "
          f"({100 * result.flash_bytes / firmware.FLASH_BYTES:.1f} %), static RAM {result.sram_bytes} B "
          f"of {firmware.SRAM_BYTES} ({100 * result.sram_bytes / firmware.SRAM_BYTES:.1f} %), {result.baud} baud,"
          f" {result.numeric} controller")
    return 0
