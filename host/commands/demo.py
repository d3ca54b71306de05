"""`kappa demo`: the main job in one command (what `make demo` runs); see host/demo.py."""

from __future__ import annotations

import argparse
from pathlib import Path

from kappa.host.commands.common import add_numeric_argument, number


def register(sub) -> None:
    parser = sub.add_parser("demo", help="the lever arm on the emulated UNO, end to end, into report/")
    parser.add_argument("--out", type=Path, default=Path("report"), help="report directory")
    parser.add_argument("--duration", type=number(0, 600, open_min=True, unit="s"), default=20.0, help="plant time of the board run [s]")
    add_numeric_argument(parser, "the float32 controller (default), or the fixed-point one on the board and in"
                                 " SIL")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kappa.codegen.errors import KappaError
    from kappa.host.demo import run_demo

    from kappa.host.outputs import Outputs

    if not 0.0 < args.duration <= 600.0:  # also refuses nan
        raise KappaError(f"--duration {args.duration:g} s: allowed 0 < duration <= 600")
    with Outputs() as outputs:   # the report appears whole, or not at all (host.outputs)
        path = outputs.final_path(run_demo(outputs.directory(args.out, "--out"), args.duration, args.numeric))
    print(f"demo: report written to {path.resolve()}")
    return 0
