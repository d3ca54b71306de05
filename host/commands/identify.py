"""`kappa identify`: fit the spec's physical parameters to a record from the board.

Online (`--port P`): the board runs a safe excitation designed from the spec (its periodic
multi-sine reference under a conservative law: longer prediction time, lower torque limit; every
failsafe on), the telemetry is recorded into --record, the board disarms and gets its settings
back. Offline (`kappa identify CAPTURE`): the same fit of a capture recorded earlier (by
`kappa telemetry capture --arm` or by an earlier `kappa identify`). Both write a parameter file
(codegen.params_file) that experiments apply with `parameters = "FILE"`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from kappa.host.commands.common import UsageError, add_port_arguments, number, open_board, print_json, warn

EPILOG = """\
The parameter file holds every fitted value. Parameters the record cannot separate (the lever arm's
masses and lengths enter only through the inertia and the gravity torque) are not identified one by
one: the output lists the combinations that are (the input gain b and the drift f at chosen points,
with 95 % intervals), and the values written are the point nearest the nominal ones that reproduces
them; fit fewer parameters (--params r1,r2) to have each one identified.

Use it: in an experiment file, parameters = "FILE" (kappa sim/sil/pil EXPERIMENT); in Python,
kappa.codegen.params_file.read(FILE).apply(spec).

exit status: 0 done; 1 bad data (too short, no excitation, saturated most of the time), a fit that
did not converge or a singular covariance: one line says which, no parameter file is written;
2 a bad argument; 3 the board faulted or rebooted during the excitation.
"""


def register(sub) -> None:
    parser = sub.add_parser("identify", help="identify the spec's physical parameters from the board or a capture",
                            epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("capture", nargs="?", type=Path, metavar="CAPTURE",
                        help="fit this capture (.csv or .mcap) instead of running the board")
    add_port_arguments(parser)
    parser.add_argument("--params", default=None, metavar="NAME,...",
                        help="physical parameters to fit (default: all of the spec's)")
    parser.add_argument("--duration", type=number(1, 3600, unit="s"), default=30.0,
                        help="seconds of excitation, board time (default 30)")
    parser.add_argument("--out", type=Path, default=None,
                        help="the parameter file, .toml or .json (default: SPEC_identified.toml)")
    parser.add_argument("--record", type=Path, default=None,
                        help="online: keep the record here, .mcap or .csv (default: the --out file with .mcap)")
    parser.add_argument("--plot", type=Path, default=None,
                        help="validation plot PNG (default: the --out file with .png)")
    parser.add_argument("--segment", type=number(0.05, 10, unit="s"), default=0.5,
                        help="length of the simulated segments [s] (default 0.5)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.set_defaults(func=run)


def _names(args: argparse.Namespace, spec) -> list[str] | None:
    if args.params is None:
        return None
    names = [n.strip() for n in args.params.split(",") if n.strip()]
    known = [p.name for p in spec.physical]
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise UsageError(f"--params {args.params!r}: {', '.join(map(repr, bad)) or 'no name'} is not a physical"
                         f" parameter of spec {spec.name!r}; allowed: {', '.join(known)}")
    if len(set(names)) != len(names):
        raise UsageError(f"--params {args.params!r}: a name is given twice")
    return names


def run(args: argparse.Namespace) -> int:
    from kappa.codegen import params_file
    from kappa.codegen.specs import load_spec
    from kappa.host.identify.capture_record import record_from_capture
    from kappa.host.identify.plot import plot_validation
    from kappa.host.outputs import Outputs, check_destination
    from kappa.host.progress import step
    from kappa.sim.identification import design_excitation, fit_parameters

    spec = load_spec(args.spec)
    names = _names(args, spec)
    out = args.out or Path(f"{spec.name}_identified.toml")
    if out.suffix.lower() not in (".toml", ".json"):
        raise UsageError(f"--out {out}: the parameter file must end in .toml or .json")
    plot = args.plot or out.with_suffix(".png")
    if args.capture is not None:
        if args.port is not None or args.record is not None:
            raise UsageError("CAPTURE fits a recorded file: --port and --record run the board; give one or the other")
        if not args.capture.is_file():
            raise UsageError(f"CAPTURE {args.capture}: no such file")
        record_path = args.capture
    else:
        record_path = args.record or out.with_suffix(".mcap")
        if record_path.suffix.lower() not in (".csv", ".mcap"):
            raise UsageError(f"--record {record_path}: the record must end in .csv or .mcap")
        check_destination(record_path, "--record", "file")
    with Outputs() as outputs:
        out_tmp = outputs.file(out, "--out")
        plot_tmp = outputs.file(plot, "--plot")
        if args.capture is None:
            from kappa.host.identify.session import run_excitation

            with open_board(args, realtime=True) as board:
                from kappa.host.commands.common import DEFAULT_BAUD
                from kappa.host.identify.session import telemetry_decimation

                baud = args.baud or DEFAULT_BAUD
                ts = board.param_get("sample_time")
                excitation = design_excitation(spec, ts * telemetry_decimation(board, baud, ts))
                print(f"kappa identify: {excitation.describe()}; recording {args.duration:g} s into {record_path}",
                      file=sys.stderr, flush=True)
                run_excitation(board, excitation, args.duration, record_path, baud)
        record = record_from_capture(record_path, spec)
        for line in record.notes:
            warn(args, line)
        with step("kappa identify", f"fitting {len(names or spec.physical)} parameter(s) to {len(record.t)} frames"):
            result = fit_parameters(spec, record, names, segment_s=args.segment)
        content = params_file.ParameterFile(result.values(), spec.name,
                                            f"kappa identify, {record_path.name} ({record.duration_s:.1f} s)",
                                            {e.name: e.unit for e in result.estimates})
        text = (json.dumps(content.to_data(), indent=2) + "\n" if out.suffix.lower() == ".json"
                else params_file.dumps_toml(content))
        out_tmp.write_text(text)
        plot_validation(result, plot_tmp, f"{spec.name}: validation fit {result.validation.fit_percent:.1f} %"
                                          f" (held-out {result.validation.duration_s:.1f} s)")
    summary = result.to_json()
    summary.update(file=str(out), plot=str(plot), record=str(record_path))
    if args.json:
        print_json(summary)
    else:
        _print_result(result, out, plot, record_path)
    return 0


def _print_result(result, out: Path, plot: Path, record_path: Path) -> None:
    print(f"{result.spec.name}: {result.frames} frames in {result.segments} segments, residual"
          f" {result.residual_std:.3g} {result.spec.units['position']}, validation fit"
          f" {result.validation.fit_percent:.1f} % on {result.validation.duration_s:.1f} s held out")
    for e in result.estimates:
        ci = f"+- {e.ci95:.3g}" if e.ci95 is not None else "(not identifiable alone)"
        print(f"  {e.name:<10} {e.value:>12.6g} {ci:<26} {e.unit}  (nominal {e.nominal:g})")
    print("identified combinations (95 %):")
    for c in result.combinations:
        print(f"  {c.name:<28} {c.value:>12.6g} +- {c.ci95:.3g} {c.unit}  (nominal {c.nominal:.6g})")
    for note in result.notes:
        print(f"note: {note}")
    print(f"wrote {out} (experiments: parameters = \"{out}\"), {plot}; record {record_path}")
