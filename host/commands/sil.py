"""`kappa sil SCENARIO`: run a paper scenario with the generated C in place of the Python law.

Same arguments and the same JSON shape as `kappa sim` (`--json`): every kappa-law run of the
scenario is a `host.sil.SilController`, i.e. the C from `kappa generate` for that run's options,
built for the host and called through ctypes; the plant, sensors and baselines are unchanged.
"""

from __future__ import annotations

import argparse

from kappa.host.commands.common import add_numeric_argument
from kappa.host.commands.sim import add_scenario_arguments


def register(sub) -> None:
    parser = sub.add_parser("sil", help="run a paper scenario with the generated C (software in the loop)")
    add_scenario_arguments(parser)
    add_numeric_argument(parser, "the float32 C, or the fixed-point C (through its float API, as the"
                                 " firmware)")
    parser.set_defaults(func=run)


def sil_backend(spec, tunables, options, label):
    """The KappaBackend of sim.scenarios: a float SilController with the Python controller's signature."""
    from kappa.host.sil import SilController

    return SilController(spec, tunables, options, label)


def run(args: argparse.Namespace) -> int:
    from kappa.codegen import backends
    from kappa.host.commands import sim
    from kappa.host.sil import sil_backend as backend_for

    label = backends.get(args.numeric).run_label
    return sim.run(args, kappa_backend=backend_for(args.numeric),
                   what="software in the loop" + (f", {label}" if label else ""))
