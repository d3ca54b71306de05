"""`kappa sim`: run the paper's scenarios in simulation (Python reference controller)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kappa.codegen.errors import ScenarioError
from kappa.host.commands.common import add_spec_argument, print_json, print_table
from kappa.host.outputs import Outputs


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Scenario name and overrides, shared by `kappa sim`, `kappa sil` and `kappa pil`."""
    parser.add_argument("scenario", nargs="?", help="scenario name (see --list), or 'all'")
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write PNG plots into DIR")
    parser.add_argument("--csv", type=Path, metavar="FILE", help="write the traces as CSV")
    parser.add_argument("--report", type=Path, metavar="DIR", help="with 'all': write DIR/report.md")
    parser.add_argument("--h", type=float, help="prediction time h [s]")
    parser.add_argument("--eps", type=float, help="observer eps [s]")
    parser.add_argument("--ts", type=float, help="control sample time [s]")
    parser.add_argument("--duration", type=float, help="simulated time [s]")
    add_spec_argument(parser)


def register(sub) -> None:
    parser = sub.add_parser("sim", help="run a paper scenario in simulation")
    add_scenario_arguments(parser)
    parser.set_defaults(func=run)


def overrides_from(args: argparse.Namespace) -> dict[str, float]:
    return {k: getattr(args, k) for k in ("h", "eps", "ts", "duration") if getattr(args, k) is not None}


def run(args: argparse.Namespace, kappa_backend=None, what: str = "simulation") -> int:
    from kappa.codegen.specs import load_spec
    from kappa.sim import report
    from kappa.sim.scenarios import SCENARIOS, resolve_settings, run_scenario

    if args.list:
        for name, scenario in SCENARIOS.items():
            print(f"{name:7s} {scenario.title}")
        return 0
    if not args.scenario:
        raise ScenarioError(f"name a scenario: {', '.join(SCENARIOS)} or all")
    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    if names[0] not in SCENARIOS:
        raise ScenarioError(f"unknown scenario {args.scenario!r}; known: {', '.join(SCENARIOS)}, all")
    if args.csv and len(names) > 1:
        raise ScenarioError("--csv takes one scenario, not 'all'")
    with Outputs() as outputs:  # every output whole, or none (host.outputs); refused before any work
        plot_dir = outputs.directory(args.plot, "--plot") if args.plot else None
        csv_path = outputs.file(args.csv, "--csv") if args.csv else None
        report_dir = outputs.directory(args.report, "--report") if args.report else None
        spec = load_spec(args.spec)
        limit = spec.tunable("torque_limit").default
        for name in names:  # refuse bad overrides before any run starts
            resolve_settings(spec, SCENARIOS[name], overrides_from(args))
        results = []
        for name in names:
            if not args.json:
                print(f"running {name} ({what}) ...", file=sys.stderr)
            results.append(run_scenario(name, overrides_from(args), kappa_backend, spec, progress=not args.json))
        for result in results:
            if plot_dir:
                report.write_plot(result, plot_dir, limit)
            if csv_path:
                report.write_csv(result, csv_path)
        if report_dir:
            path = outputs.final_path(report.write_report(results, report_dir, limit))
    if args.report and not args.json:
        print(f"report written to {path}", file=sys.stderr)
    if args.json:
        print_json(results[0].to_json() if len(results) == 1 else {"scenarios": [r.to_json() for r in results]})
    else:
        for result in results:
            _print_summary(result)
    return 0


def _print_summary(result) -> None:
    """The runs' metrics as a table (plain text, never cut, when stdout is not a terminal) and
    each claim checked."""
    columns = ["run", "RMS err [rad]", "max err [rad]", "peak tau [N m]", "RMS tau [N m]", "saturated"]
    rows = [[r.label, f"{r.metrics['rms_error_rad']:.4f}", f"{r.metrics['max_error_rad']:.4f}",
             f"{r.metrics['peak_torque_nm']:.3f}", f"{r.metrics['rms_torque_nm']:.3f}",
             f"{r.metrics['saturated_fraction']:.3f}"] for r in result.runs]
    print_table(f"{result.name}: {result.title}", columns, rows, right=tuple(columns[1:]))
    for c in result.claims:
        print(f"  {'holds' if c.holds else 'FAILS'} {c.text}: {c.measured}")
