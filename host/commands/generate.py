"""`kappa generate`: write the controller C, its headers and the manifest for a spec.

    kappa generate [--spec NAME|PATH] [--numeric float] [--out DIR]
                   [--discretisation euler|zoh|current] [--model-assisted] [--velocity-source observer|gyro]
                   [--check] [--json]

Default output is firmware/generated/ (the committed copy for the default spec and options).
`--check` writes nothing and exits 1 if DIR differs from a fresh generation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kappa.codegen import paths
from kappa.host.commands.common import add_numeric_argument, add_spec_argument, print_json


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
    parser.add_argument("--out", type=Path, default=None, help="output directory (default firmware/generated)")
    add_option_arguments(parser)
    parser.add_argument("--check", action="store_true", help="only compare DIR with a fresh generation")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kappa.codegen import generate as gen
    from kappa.codegen.specs import load_spec

    from kappa.host.outputs import check_destination
    from kappa.host.progress import step

    if args.out is not None and not args.check:
        check_destination(args.out, "--out", "dir")   # before the work: one line, nothing written
    with step("kappa generate", f"loading the spec {args.spec}"):
        spec = load_spec(args.spec)
    options = options_from(args)
    out = args.out if args.out is not None else paths.default_generate_dir()
    if args.numeric == "fixed":
        return _run_fixed(args, spec, options, Path(out))
    if args.check:
        differ = gen.differences(spec, out, options, args.numeric)
        if args.json:
            print_json({"out": str(out), "up_to_date": not differ, "differ": differ})
        elif differ:
            print(f"kappa generate: {out} is stale: {', '.join(differ)} differ; run `kappa generate`", file=sys.stderr)
        else:
            print(f"{out} is up to date", file=sys.stderr)
        return 1 if differ else 0
    with step("kappa generate", f"generating the C for {spec.name}"):
        written = gen.generate(spec, options, out, args.numeric)  # each file written whole (codegen.generate)
    if args.json:
        print_json({"spec": spec.name, "hash32": f"0x{spec.hash32:08X}", "options": options.label,
                    "numeric": args.numeric, "files": {k: str(v) for k, v in written.items()}})
    else:
        for path in written.values():
            print(path)
    return 0


def _run_fixed(args: argparse.Namespace, spec, options, out: Path) -> int:
    """The fixed-point back end: analysis, proof, emission; prints the proven bounds."""
    from kappa.codegen.fixed.backend import format_report, generate_fixed, render_fixed

    if args.check:
        files = render_fixed(spec, options).files
        differ = [n for n, text in files.items() if not (out / n).exists() or (out / n).read_text() != text]
        if args.json:
            print_json({"out": str(out), "up_to_date": not differ, "differ": differ})
        elif differ:
            print(f"kappa generate: {out} is stale: {', '.join(differ)} differ", file=sys.stderr)
        return 1 if differ else 0
    from kappa.codegen.fixed.backend import cached_build, meets_budget, verdict
    from kappa.codegen.fixed.progress import terminal_bar

    with terminal_bar():
        build = cached_build(spec, options)
    report = generate_fixed(spec, options, out)
    if args.json:
        print_json({"spec": spec.name, "options": options.label, "numeric": "fixed", "out": str(out),
                    "bounds": report["bounds"], "meets_budget": meets_budget(report), "verdict": verdict(report),
                    "design_from_cache": build.cached_from is not None})
    else:
        if build.cached_from is not None:
            print(f"fixed-point design read from the cache ({build.cached_from})", file=sys.stderr)
        print(format_report(report))
    return 0
