"""`kappa sil EXPERIMENT`: run an experiment with the generated C in place of the Python law.

Same arguments and the same JSON shape as `kappa sim` (`--json`): every kappa-law run of the
experiment (implementation "auto") is a `host.sil.SilController`, i.e. the C from `kappa generate`
for that run's options and `--numeric` (the back end of codegen.backends), built for the host and
called through ctypes; the plant, sensors and baselines are unchanged. Without --json the back
end's summary of each design it ran follows the runs (the fixed point's proven bound, ending with
its verdict line).
"""

from __future__ import annotations

import argparse

from kappa.host.commands.common import add_numeric_argument
from kappa.host.commands.sim import add_scenario_arguments


def register(sub) -> None:
    parser = sub.add_parser("sil", help="run an experiment with the generated C (software in the loop)")
    add_scenario_arguments(parser)
    add_numeric_argument(parser, "the float32 C, or the fixed-point C (through its float API, as the"
                                 " firmware)")
    parser.set_defaults(func=run)


def sil_backend(spec, tunables, options, label):
    """The KappaBackend of sim.experiment_run: a float SilController with the Python controller's signature."""
    from kappa.host.sil import SilController

    return SilController(spec, tunables, options, label)


def run(args: argparse.Namespace) -> int:
    from kappa.codegen import backends
    from kappa.host.commands import sim
    from kappa.host.progress import step
    from kappa.host.sil import SilController, implementation_name

    backend = backends.get(args.numeric)
    used: dict = {}

    def kappa_backend(spec, tunables, options, label):
        # the back end's own progress (the fixed point's design bar) inside the command's step
        with backend.progress(), step("kappa sil", f"building the {backend.code_label} for {label}"):
            controller = SilController(spec, tunables, options, label, numeric=backend)
        used.setdefault((spec.hash, controller.options), (spec, controller.options))
        return controller

    label = backend.run_label
    code = sim.run(args, kappa_backend=kappa_backend, what="software in the loop" + (f", {label}" if label else ""),
                   auto_implementation=implementation_name(backend))
    if not args.json:
        for spec, options in used.values():
            for line in backend.summary(spec, options):
                print(line)
    return code
