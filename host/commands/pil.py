"""`kappa pil SCENARIO`: run a paper scenario with the firmware in the loop.

Same arguments and the same JSON shape as `kappa sim` (`--json`), plus `--port`: every
kappa-law run of the scenario is a `host.pil.PilController`, i.e. the firmware on a board
computing each step from the measurements the host sends over the serial protocol (PIL_STEP),
while the plant, sensors and baselines run on the host. `--port sim` (the default) starts the
emulated board (simavr) with firmware built for the spec and each run's controller options;
a real port needs a board flashed with firmware for the options the scenario uses. After the
runs, stderr gets each kappa run's step cycles as the firmware counted them.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from kappa.host.commands.common import add_numeric_argument
from kappa.host.commands.sim import add_scenario_arguments


def register(sub) -> None:
    parser = sub.add_parser("pil", help="run a paper scenario with the firmware in the loop (PIL_STEP)")
    add_scenario_arguments(parser)
    parser.add_argument("--port", default="sim",
                        help="'sim' (emulated board, default), a serial device or a pyserial URL")
    parser.add_argument("--baud", type=int, default=115200, help="serial baud rate (default 115200)")
    add_numeric_argument(parser, "the float32 controller, or the fixed-point one (firmware built with"
                                 " kappa build --numeric fixed)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kappa.host.commands import sim
    from kappa.host.pil import PilBackend

    from kappa.codegen import backends

    label = backends.get(args.numeric).run_label
    what = "processor in the loop" + (f", {label}" if label else "")
    with PilBackend(args.port, spec_name=args.spec, baud=args.baud, numeric=args.numeric) as backend:
        status = sim.run(args, kappa_backend=backend, what=what)
        for line in step_cycle_lines(backend.controllers):
            print(line, file=sys.stderr)
        return status


def step_cycle_lines(controllers) -> list[str]:
    """What each run's step cost on the board, as the firmware counted it (PIL_RESULT.cycles)."""
    lines = []
    for c in controllers:
        if c.cycles:
            cycles = np.array(c.cycles)
            lines.append(f"  board step, {c.label}: {int(cycles.min())}-{int(cycles.max())} cycles"
                         f" (mean {cycles.mean():.0f}) over {cycles.size} steps")
    return lines
