"""`kappa demo`: the main job in one command (what `make demo` runs).

With the firmware and the emulator available it runs the lever arm on the emulated UNO; until
then (or with --simulate) it runs the paper's scenarios in simulation. Either way it writes
`report/` and prints where it is.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub) -> None:
    parser = sub.add_parser("demo", help="run the default lever-arm demo and write report/")
    parser.add_argument("--out", type=Path, default=Path("report"), help="report directory")
    parser.add_argument("--simulate", action="store_true", help="simulation only (no emulated board)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from codegen.specs import load_spec
    from sim import report
    from sim.scenarios import SCENARIOS, run_scenario

    spec = load_spec()
    results = []
    for name in SCENARIOS:
        print(f"demo: simulating {name} ...", file=sys.stderr)
        results.append(run_scenario(name, spec=spec, progress=True))
    path = report.write_report(results, args.out, spec.tunable("torque_limit").default)
    print(f"demo: report written to {path.resolve()}")
    return 0
