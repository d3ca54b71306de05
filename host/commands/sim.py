"""`kappa sim EXPERIMENT`: run an experiment in simulation (the Python reference controller).

EXPERIMENT is a paper experiment's name (fig3 ... fig13, see --list), `all` of them, or an
experiment file (.toml; or a .json echo of an earlier run, which reproduces it bit for bit).
`--set key.path=value` changes any key of the file (repeatable); `--spec` runs it for another
spec; --h, --eps, --ts and --duration are shorthands. The experiment is checked before any run
starts, so a bad file or value writes nothing. `kappa sil` and `kappa pil` take the same
arguments and run the same experiment with the generated C and on the board.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kappa.codegen.errors import ScenarioError
from kappa.host.commands.common import print_json, print_table
from kappa.host.outputs import Outputs


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Experiment and overrides, shared by `kappa sim`, `kappa sil` and `kappa pil`."""
    parser.add_argument("scenario", nargs="?", metavar="EXPERIMENT",
                        help="a paper experiment (see --list), 'all', or an experiment file (.toml, or a .json echo)")
    parser.add_argument("--list", action="store_true", help="list the paper experiments and exit")
    parser.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", dest="sets",
                        help="change a key of the experiment (repeatable), e.g. --set duration=5"
                             " --set controllers.0.tunables.observer_eps=0.03")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object on stdout (metrics, windows, and the resolved experiment)")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write PNG plots into DIR")
    parser.add_argument("--csv", type=Path, metavar="FILE", help="write the traces as CSV")
    parser.add_argument("--report", type=Path, metavar="DIR", help="write DIR/report.md with the claims checked")
    parser.add_argument("--h", type=float, help="shorthand: prediction time h [s] of every controller")
    parser.add_argument("--eps", type=float, help="shorthand: observer eps [s] of every controller")
    parser.add_argument("--ts", type=float, help="shorthand: --set sample_time=TS [s]")
    parser.add_argument("--duration", type=float, help="shorthand: --set duration=T [s]")
    parser.add_argument("--spec", default=None,
                        help="run the experiment for this spec (built-in name or path to a spec .py file)")


def register(sub) -> None:
    parser = sub.add_parser("sim", help="run an experiment (a paper figure or your file) in simulation")
    add_scenario_arguments(parser)
    parser.set_defaults(func=run)


def overrides_from(args: argparse.Namespace) -> dict[str, float]:
    return {k: getattr(args, k) for k in ("h", "eps", "ts", "duration") if getattr(args, k) is not None}


def host_implementations() -> dict:
    """The generated C back ends an experiment may ask for by name (implementation = "float_c",
    "fixed_c": one per back end of codegen.backends, host.sil.implementation_name); each back end
    is imported only when a run uses it."""
    from kappa.codegen import backends
    from kappa.host.sil import implementation_name, sil_backend

    return {implementation_name(numeric): sil_backend(numeric) for numeric in backends.NUMERICS}


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse output paths that cannot be written before anything runs (host.outputs' rules,
    the same lines as every other command's outputs)."""
    from kappa.host.outputs import check_destination

    for option, path, kind in (("--plot", args.plot, "dir"), ("--report", args.report, "dir"), ("--csv", args.csv, "file")):
        if path is not None:
            check_destination(path, option, kind)


def load_all(args: argparse.Namespace) -> list:
    """Every experiment the command line names, resolved and checked (nothing has run yet)."""
    from kappa.sim.experiment import load_experiment, paper_names

    if not args.scenario:
        raise ScenarioError(f"name an experiment: {', '.join(paper_names())}, all, or a .toml file")
    names = paper_names() if args.scenario == "all" else [args.scenario]
    if args.csv and len(names) > 1:
        raise ScenarioError("--csv takes one experiment, not 'all'")
    _check_outputs(args)
    return [load_experiment(name, args.sets, spec=args.spec, shorthands=overrides_from(args)) for name in names]


def run(args: argparse.Namespace, kappa_backend=None, what: str = "simulation", auto_implementation: str = "python",
        experiments: list | None = None) -> int:
    from kappa.sim import report
    from kappa.sim.experiment_run import run_experiment
    from kappa.sim.scenarios import SCENARIOS

    if args.list:
        for name, scenario in SCENARIOS.items():
            print(f"{name:7s} {scenario.title}")
        return 0
    experiments = experiments if experiments is not None else load_all(args)
    with Outputs() as outputs:  # every output whole, or none (host.outputs); refused before any run
        plot_dir = outputs.directory(args.plot, "--plot") if args.plot else None
        csv_path = outputs.file(args.csv, "--csv") if args.csv else None
        report_dir = outputs.directory(args.report, "--report") if args.report else None
        results = []
        for experiment in experiments:
            if not args.json:
                print(f"running {experiment.name} ({what}) ...", file=sys.stderr)
            results.append(run_experiment(experiment, kappa_backend, host_implementations(), progress=not args.json,
                                          auto_implementation=auto_implementation))
        for result in results:
            if plot_dir:
                report.write_plot(result, plot_dir)
            if csv_path:
                report.write_csv(result, csv_path)
        if report_dir:
            path = outputs.final_path(report.write_report(results, report_dir))
    if args.report and not args.json:
        print(f"report written to {path}", file=sys.stderr)
    if args.json:
        print_json(results[0].to_json() if len(results) == 1 else {"scenarios": [r.to_json() for r in results]})
    else:
        for result in results:
            _print_summary(result)
    return _diverged(results, args.command)


def _diverged(results, command: str) -> int:
    """Exit status 1, with one line, if any run diverged (its plant state stopped being finite)."""
    for result in results:
        for r in result.runs:
            if r.trace.diverged_at_s is not None:
                print(f"kappa {command}: error: run {r.label!r} of {result.name} diverged at t ="
                      f" {r.trace.diverged_at_s:g} s (the plant state was no longer finite)", file=sys.stderr)
                return 1
    return 0


def _print_summary(result) -> None:
    """The runs' metrics as a table, in the experiment's units (plain text, never cut, when
    stdout is not a terminal), and each claim checked with the window it is scored on."""
    pos, torque = result.units["position"], result.units["torque"]
    windows = [w for w in (result.runs[0].windows if result.runs else {}) if w != "whole"]
    columns = ["run", "sensors", f"RMS err [{pos}]", f"max err [{pos}]", f"peak tau [{torque}]",
               f"RMS tau [{torque}]", "saturated"] + [f"RMS err {w} [{pos}]" for w in windows]
    rows = []
    for r in result.runs:
        cells = [f"{r.metric('rms_error'):.4f}", f"{r.metric('max_error'):.4f}", f"{r.metric('peak_torque'):.3f}",
                 f"{r.metric('rms_torque'):.3f}", f"{r.metrics['saturated_fraction']:.3f}"]
        rows.append([r.label, r.sensors_used, *cells, *(f"{r.metric('rms_error', w):.4f}" for w in windows)])
    print_table(f"{result.name}: {result.title}", columns, rows, right=tuple(columns[2:]))
    for c in result.claims:
        note = f" ({c.note})" if c.note else ""
        print(f"  {'holds' if c.holds else 'FAILS'} [{c.window}]{note} {c.text}: {c.measured}")
