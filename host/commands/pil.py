"""`kappa pil EXPERIMENT`: run an experiment with the firmware in the loop.

Same arguments and the same JSON shape as `kappa sim` (`--json`), plus `--port`: every
kappa-law run of the experiment is a `host.pil.PilController`, i.e. the firmware on a board
computing each step from the measurements the host sends over the serial protocol (PIL_STEP),
while the plant, sensors and baselines run on the host. `--port sim` (the default) starts the
emulated board (simavr) with firmware built for the experiment's spec (with its parameter file's
values, if it has one) and each run's controller options;
a real port needs a board flashed with firmware for the options the scenario uses. After the
runs, stderr gets each kappa run's step cycles as the firmware counted them.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from kappa.host.commands.common import add_numeric_argument, baud_rate, warn, with_progress
from kappa.host.commands.sim import add_scenario_arguments


def register(sub) -> None:
    parser = sub.add_parser("pil", help="run an experiment with the firmware in the loop (PIL_STEP)")
    add_scenario_arguments(parser)
    parser.add_argument("--port", default="sim",
                        help="'sim' (emulated board, default), a serial device or a pyserial URL")
    parser.add_argument("--baud", type=baud_rate, default=115200, help="serial baud rate (default 115200)")
    add_numeric_argument(parser, "the float32 controller, or the fixed-point one (firmware built with"
                                 " kappa build --numeric fixed)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kappa.codegen import backends
    from kappa.codegen.errors import ScenarioError
    from kappa.host.commands import sim
    from kappa.host.pil import PilBackend

    if args.list:
        return sim.run(args)
    experiments = sim.load_all(args)  # every experiment checked before a board starts
    if len({e.spec.hash for e in experiments}) > 1:
        raise ScenarioError("these experiments are for different specs; allowed: one spec per kappa pil")
    spec = experiments[0]
    label = backends.get(args.numeric).run_label
    what = "processor in the loop" + (f", {label}" if label else "")
    with PilBackend(args.port, spec_name=spec.config.spec, spec=spec.spec, baud=args.baud,
                    numeric=args.numeric) as backend:
        status = sim.run(args, kappa_backend=with_progress(backend, "kappa pil", "building and starting the board"),
                         what=what, auto_implementation="board", experiments=experiments)
        for line in step_cycle_lines(backend.controllers):
            print(line, file=sys.stderr)
        warnings = {c.hello.defaults_warning for c in backend.controllers if getattr(c, "hello", None)} - {None}
        for line in sorted(warnings):   # a board on its defaults says so (host.board.Hello)
            warn(args, line)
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
