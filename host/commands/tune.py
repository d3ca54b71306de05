"""`kappa tune EXPERIMENT`: robust values of the law's tunables over the experiment's Monte Carlo uncertainty.

The experiment file's [tune] table says which tunables to search (bounds inside the spec's),
what is uncertain (distributions of physical parameters, the disturbance, the encoder, delays,
the gyro noise), the objective (a percentile, P95 by default, of the per-sample RMS tracking
error in a window) and the constraints; the options below override it. Every candidate is run on
the same samples (common random numbers); the result is scored again, against the spec's
defaults, on a fresh set drawn with another seed. The same seed gives the same result on one
worker, on --workers K and on --dask. --apply sets the tuned values on a board.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from kappa.host.commands.common import UsageError, add_port_arguments, print_json, print_table
from kappa.host.outputs import Outputs, check_destination

PLOTS = ("pareto.png", "distributions.png")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; allowed: 1 or more")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; allowed: 0 <= seed < 2^63")
    return value


def register(sub) -> None:
    parser = sub.add_parser("tune", help="tune the law's tunables robustly over Monte Carlo uncertainty",
                            description=__doc__.splitlines()[0])
    parser.add_argument("scenario", metavar="EXPERIMENT",
                        help="an experiment file (.toml or .json) with a [tune] table, or a shipped example's name"
                             " (lever_arm_robust)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", dest="sets",
                        help="change a key of the experiment (repeatable), e.g. --set tune.samples=200")
    parser.add_argument("--trials", type=_positive_int, help="candidates to evaluate (default: tune.trials)")
    parser.add_argument("--samples", type=_positive_int, help="Monte Carlo samples per candidate (default: tune.samples)")
    parser.add_argument("--seed", type=_seed, help="seed of the tuning set and the search (default: tune.seed)")
    parser.add_argument("--fresh-seed", type=_seed, help="seed of the fresh set the result is checked on (default: seed + 1)")
    parser.add_argument("--fresh-samples", type=_positive_int, help="samples of the fresh set (default: --samples)")
    parser.add_argument("--objective", metavar="pNN[:WINDOW]",
                        help="the percentile of the per-sample RMS error, and the window (default: tune.objective)")
    parser.add_argument("--tunable", action="append", default=[], metavar="NAME=LOW:HIGH",
                        help="search NAME within [LOW, HIGH] (repeatable; replaces tune.tunables)")
    parser.add_argument("--constraint", action="append", default=[], metavar="NAME=VALUE",
                        help="saturated_fraction, rms_torque, torque_variation (a bound on the percentile),"
                             " observer_stable (true/false), observer_margin (repeatable)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, default=1, help="local worker processes (default 1)")
    where.add_argument("--dask", metavar="tcp://HOST:PORT", help="send the batches to this Dask scheduler")
    parser.add_argument("--batch-size", type=_positive_int, default=None,
                        help="samples per task (default 64; the result does not depend on it)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--out", type=Path, metavar="FILE",
                        help="write the experiment with the tuned values (JSON; kappa sim/sil/pil run it)")
    parser.add_argument("--result", type=Path, metavar="FILE", help="write the JSON object to FILE as well")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write pareto.png and distributions.png into DIR")
    parser.add_argument("--apply", action="store_true", help="set the tuned values on the board at --port")
    parser.add_argument("--save", action="store_true",
                        help="with --apply: also save them to the board's EEPROM (with --port sim each command boots"
                             " a fresh emulated board: only what is saved carries over)")
    add_port_arguments(parser)
    parser.set_defaults(func=run)


def _sets(args: argparse.Namespace) -> list[str]:
    sets = list(args.sets)
    if args.objective:
        text, _, window = args.objective.partition(":")
        if not (text[:1] in "pP" and text[1:]):
            raise UsageError(f"--objective {args.objective}: expected pNN or pNN:WINDOW, e.g. p95 or p90:after_startup")
        try:
            q = float(text[1:])
        except ValueError:
            raise UsageError(f"--objective {args.objective}: {text[1:]!r} is not a number") from None
        sets.append(f"tune.objective.percentile={q!r}")
        if window:
            sets.append(f"tune.objective.window={json.dumps(window)}")
    for item in args.tunable:
        name, sep, rng = item.partition("=")
        low, sep2, high = rng.partition(":")
        if not (sep and sep2):
            raise UsageError(f"--tunable {item}: expected NAME=LOW:HIGH, e.g. prediction_time=0.05:0.5")
        sets.append(f"tune.tunables={{{name.strip()} = [{low.strip()}, {high.strip()}]}}" if item is args.tunable[0]
                    else f"tune.tunables.{name.strip()}=[{low.strip()}, {high.strip()}]")
    for item in args.constraint:
        name, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--constraint {item}: expected NAME=VALUE, e.g. saturated_fraction=0.05")
        sets.append(f"tune.constraints.{name.strip()}={value.strip()}")
    return sets


def _source(name: str):
    """A file, or the name of a shipped example (sim/tuning/examples/NAME.toml)."""
    from kappa.sim.tuning import EXAMPLES_DIR

    example = EXAMPLES_DIR / f"{name}.toml"
    return example if not Path(name).exists() and example.is_file() else name


def _check_apply(args: argparse.Namespace, experiment) -> None:
    if args.save and not args.apply:
        raise UsageError("--save saves what --apply sets: give --apply too")
    if not args.apply:
        return
    if "innovation_limit" in experiment.config.tune.tunables:
        raise UsageError("--apply: innovation_limit is fixed when the firmware is generated, not a board parameter;"
                         " allowed: tune it without --apply and regenerate (kappa generate), or tune the others")


def run(args: argparse.Namespace) -> int:
    from kappa.sim.experiment import load_experiment
    from kappa.sim.tuning import report
    from kappa.sim.tuning.evaluate import evaluator
    from kappa.sim.tuning.search import Tuner

    for option, path, kind in (("--plot", args.plot, "dir"), ("--out", args.out, "file"),
                               ("--result", args.result, "file")):
        if path is not None:
            check_destination(path, option, kind)
    experiment = load_experiment(_source(args.scenario), _sets(args))
    if experiment.config.tune is None:
        raise UsageError(f"{args.scenario}: the experiment has no [tune] table; allowed: a file with [tune] and"
                         " tune.tunables (README: kappa tune)")
    _check_apply(args, experiment)
    tune = experiment.config.tune
    settings = {"samples": args.samples or tune.samples, "trials": args.trials or tune.trials,
                "seed": args.seed if args.seed is not None else tune.seed}
    with Outputs() as outputs:
        plot_dir = outputs.directory(args.plot, "--plot") if args.plot else None
        out_path = outputs.file(args.out, "--out") if args.out else None
        result_path = outputs.file(args.result, "--result") if args.result else None
        if not args.json:
            print(f"tuning {experiment.name}: {settings['trials']} trials x {settings['samples']} samples ...",
                  file=sys.stderr)
        with evaluator(args.workers, args.dask) as ev:
            tuner = Tuner(experiment, evaluator=ev, batch_size=args.batch_size)
            result = tuner.run(settings["trials"], settings["samples"], settings["seed"], args.fresh_seed,
                               args.fresh_samples)
        obj = report.to_json(result, settings)
        obj["command"] = _command_line(args, settings, result)
        if plot_dir:
            report.plot_pareto(result, plot_dir / PLOTS[0])
            report.plot_distributions(result, plot_dir / PLOTS[1])
        if out_path:
            out_path.write_text(json.dumps(report.tuned_experiment(result), indent=2) + "\n")
        if result_path:
            result_path.write_text(json.dumps(_clean(obj), indent=1, allow_nan=False) + "\n")
    applied = None
    if args.apply and result.tuned is not None:
        applied = _apply(args, experiment, result.tuned)
        obj["applied"] = applied
    if args.json:
        print_json(obj)
    else:
        _print_summary(obj, applied)
    if result.tuned is None:
        print("kappa tune: error: no candidate met the constraints (see the trials in --json); nothing tuned",
              file=sys.stderr)
        return 1
    return 0


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _command_line(args, settings, result) -> str:
    parts = ["kappa tune", args.scenario, *(f"--set {s}" for s in args.sets), f"--trials {settings['trials']}",
             f"--samples {settings['samples']}", f"--seed {settings['seed']}", f"--fresh-seed {result.fresh_seed}",
             f"--fresh-samples {result.fresh_samples}"]
    return " ".join(parts)


def _apply(args: argparse.Namespace, experiment, tuned: dict[str, float]) -> dict:
    """Set each tuned value; the board answers with the value it applied or refuses (old value kept)."""
    from kappa.host.board import BoardRefused
    from kappa.host.commands.common import open_board
    from kappa.host.commands.emulated import DEFAULT_SPEC

    if getattr(args, "spec", DEFAULT_SPEC) == DEFAULT_SPEC and experiment.spec.name != DEFAULT_SPEC:
        args.spec = experiment.config.spec  # --port sim: the emulated board runs the experiment's spec
    applied = {}
    with open_board(args) as board:
        spec_name = ((board.manifest or {}).get("spec") or {}).get("name")
        if spec_name is not None and spec_name != experiment.spec.name:
            raise UsageError(f"--apply: the board runs spec {spec_name!r}, the experiment is for"
                             f" {experiment.spec.name!r}; allowed: a board built for {experiment.spec.name!r}")
        for name, value in tuned.items():
            board.param_id(name)  # raises with the known names
            try:
                applied[name] = board.param_set(name, value)
            except BoardRefused as exc:  # the board keeps its old value; say what was applied before
                done = ", ".join(f"{k} = {v:g}" for k, v in applied.items()) or "nothing"
                raise BoardRefused(f"--apply: {exc}; applied before it: {done}", exc.status, exc.value) from None
        if args.save:
            board.save()
    return applied


def _print_summary(obj: dict, applied: dict | None) -> None:
    units = obj["units"]
    pos = units["position"]
    o = obj["objective"]
    rows = []
    for name in obj["bounds"]:
        lo, hi = obj["bounds"][name]
        tuned = obj["tuned"][name] if obj["tuned"] else float("nan")
        rows.append([name, f"{obj['default'][name]:.4g}", f"{tuned:.4g}", f"[{lo:g}, {hi:g}]"]
                    + ([f"{applied[name]:.6g}" if name in applied else ""] if applied else []))
    print_table(f"{obj['experiment_name']}: tuned values",
                ["tunable", "default", "tuned", "bounds"] + (["applied"] if applied else []), rows,
                right=("default", "tuned", "applied"))

    def fmt(x):
        return "inf" if x is None else f"{x:.4g}"

    print(f"objective {o['name']} ({o['window']}), fresh set of {obj['fresh_samples']} samples, seed"
          f" {obj['fresh_seed']}: default {fmt(o['default'])} {pos}, tuned {fmt(o['tuned'])} {pos}")
    for name, c in obj["constraints"].items():
        print(f"  constraint {name}: tuned {fmt(c['value'])} (default {fmt(c['default'])}), limit {c['limit']:g}:"
              f" {'met' if c['met'] else 'NOT met'}")
