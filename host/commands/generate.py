"""`kappa generate`: write the controller C, its headers and the manifest for a spec.

    kappa generate [--spec NAME|PATH] [--params FILE] [--numeric float|fixed] [--out DIR]
                   [--discretisation euler|zoh|current] [--model-assisted] [--velocity-source observer|gyro]
                   [--check] [--json]

Default output is firmware/generated/ (the committed copy for the default spec and options).
`--check` writes nothing and exits 1 if DIR differs from a fresh generation. Both numerics go
through `codegen.backends` (render, write, compare); the text output is the written paths and the
back end's summary (the fixed point's proven bounds, ending with the verdict line); a fixed-point
design over a second shows a progress bar on a terminal.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kappa.codegen import paths
from kappa.host.commands.common import (add_numeric_argument, add_params_argument, add_spec_argument, print_json,
                                        spec_with_params)


def add_option_arguments(parser: argparse.ArgumentParser) -> None:
    """The ControllerOptions flags, shared by the commands that generate C."""
    from kappa.codegen import observer
    from kappa.codegen.controller import VELOCITY_SOURCES, ControllerOptions

    defaults = ControllerOptions()
    parser.add_argument("--discretisation", choices=observer.DISCRETISATIONS, default=defaults.discretisation,
                        help=f"ESO discretisation (default {defaults.discretisation})")
    parser.add_argument("--model-assisted", action="store_true", default=defaults.model_assisted,
                        help="keep the nominal model f_nom in the law (the ESO estimates the rest)")
    parser.add_argument("--velocity-source", choices=VELOCITY_SOURCES, default=defaults.velocity_source,
                        help=f"velocity in the law (default {defaults.velocity_source})")
    parser.add_argument("--innovation-limit", type=_limit, default=defaults.innovation_limit, metavar="RAD|none",
                        help=f"clamp of the ESO innovation y - xh1 (default {defaults.innovation_limit:g} rad;"
                             " none: the paper's unclamped ESO)")


def _limit(text: str) -> float | None:
    """--innovation-limit: a number of rad or none, checked by ControllerOptions itself."""
    from kappa.codegen.controller import ControllerOptions
    from kappa.codegen.errors import SpecError

    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
        ControllerOptions(innovation_limit=value).validate()
    except (ValueError, SpecError):
        raise argparse.ArgumentTypeError(f"{text!r}: a positive number of rad, or none") from None
    return value


def options_from(args: argparse.Namespace):
    from kappa.codegen.controller import ControllerOptions

    return ControllerOptions(args.discretisation, args.model_assisted, args.velocity_source,
                             args.innovation_limit).validate()


def register(sub) -> None:
    parser = sub.add_parser("generate", help="generate the controller C and manifest from a spec")
    add_spec_argument(parser)
    add_numeric_argument(parser, "float32 C, or fixed point with a proven error bound (written beside the float"
                                 " files as kappa_controller_fixed.{h,c} and kappa_fixed.json)")
    add_params_argument(parser)
    parser.add_argument("--out", type=Path, default=None, help="output directory (default firmware/generated)")
    add_option_arguments(parser)
    parser.add_argument("--check", action="store_true", help="only compare DIR with a fresh generation")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Either back end (codegen.backends): render, then compare (--check) or write and report."""
    from kappa.codegen import backends
    from kappa.codegen.specs import load_spec
    from kappa.host.outputs import check_destination
    from kappa.host.progress import step

    if args.out is not None and not args.check:
        check_destination(args.out, "--out", "dir")   # before the work: one line, nothing written
    with step("kappa generate", f"loading the spec {args.spec}"):
        spec = spec_with_params(args.spec, args.params)
    options = options_from(args)
    out = Path(args.out if args.out is not None else paths.default_generate_dir())
    backend = backends.get(args.numeric)
    if args.check:
        with backend.progress():
            differ = backends.differences(backends.render(spec, options, backend), out)
        if args.json:
            print_json({"out": str(out), "numeric": args.numeric, "up_to_date": not differ, "differ": differ})
        elif differ:
            print(f"kappa generate: {out} is stale: {', '.join(differ)} differ; run `kappa generate"
                  f" --numeric {args.numeric}`", file=sys.stderr)
        else:
            print(f"{out} is up to date", file=sys.stderr)
        return 1 if differ else 0
    with backend.progress(), step("kappa generate", f"generating the {backend.code_label} for {spec.name}"):
        done = backends.generate(spec, options, out, backend)  # each file written whole (codegen.backends)
    for note in done.rendering.notes:
        print(note, file=sys.stderr)
    if args.json:
        print_json({"spec": spec.name, "hash32": f"0x{spec.hash32:08X}", "options": options.label,
                    "numeric": args.numeric, "out": str(out), "files": {k: str(v) for k, v in done.paths.items()},
                    **done.rendering.brief})
    else:
        for path in done.paths.values():
            print(path)
        for line in done.rendering.summary:
            print(line)
    return 0
