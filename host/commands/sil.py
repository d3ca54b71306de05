"""`kappa sil EXPERIMENT`: run an experiment with the generated C in place of the Python law.

Same arguments and the same JSON shape as `kappa sim` (`--json`): every kappa-law run of the
experiment (implementation "auto") is a `host.sil.SilController`, i.e. the C from `kappa generate`
for that run's options, built for the host and called through ctypes; the plant, sensors and
baselines are unchanged.
"""

from __future__ import annotations

import argparse

from kappa.host.commands.common import add_numeric_argument, with_progress
from kappa.host.commands.sim import add_scenario_arguments


def register(sub) -> None:
    parser = sub.add_parser("sil", help="run an experiment with the generated C (software in the loop)")
    add_scenario_arguments(parser)
    add_numeric_argument(parser, "the float32 C, or the fixed-point C (through its float API, as the"
                                 " firmware)")
    parser.set_defaults(func=run)


def sil_backend(spec, tunables, options, label):
    """The KappaBackend of sim.experiment_run: a SilController with the Python controller's signature."""
    from kappa.host.sil import SilController

    return SilController(spec, tunables, options, label)


def run(args: argparse.Namespace) -> int:
    from kappa.host.commands import sim

    if args.numeric == "fixed":
        return _run_fixed(args)
    return sim.run(args, kappa_backend=with_progress(sil_backend, "kappa sil", "building the C"),
                   what="software in the loop", auto_implementation="float_c")


def _run_fixed(args: argparse.Namespace) -> int:
    """The scenario with the fixed-point C; then, without --json, the proven bound of each
    design it ran, ending with the verdict line (codegen.fixed.backend.format_report)."""
    from kappa.codegen.fixed.backend import format_report
    from kappa.codegen.fixed.progress import terminal_bar
    from kappa.host.commands import sim
    from kappa.host.progress import step
    from kappa.host.sil_fixed import fixed_backend

    designs: dict = {}

    def backend(spec, tunables, options, label):
        with terminal_bar(), step("kappa sil", f"building the fixed-point C for {label}"):
            controller = fixed_backend(spec, tunables, options, label)   # the design or its cache entry
        designs.setdefault((spec.hash, controller.options), controller.library.build)
        return controller

    code = sim.run(args, kappa_backend=backend, what="software in the loop, fixed point",
                   auto_implementation="fixed_c")
    if not args.json:
        for build in designs.values():
            print(format_report(build.report))
    return code
