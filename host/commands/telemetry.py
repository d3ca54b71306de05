"""`kappa telemetry capture|plot`: record the board's telemetry to CSV or MCAP, and plot a capture."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kappa.codegen.errors import KappaError
from kappa.host.commands.common import add_port_arguments, open_board, print_json


def register(sub) -> None:
    parser = sub.add_parser("telemetry", help="capture the board's telemetry, or plot a capture")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    cap = actions.add_parser("capture", help="record telemetry into FILE.csv or FILE.mcap",
                             epilog="Exit status 3: the capture is complete, but the board raised a fault"
                                    " during it (each is named on stderr, and in the summary's 'faults')."
                                    " Missed control periods are a warning on stderr (exit status 0) and"
                                    " the summary's 'overruns'.")
    add_port_arguments(cap)
    cap.add_argument("--duration", type=float, default=10.0, help="seconds to record")
    cap.add_argument("--out", type=Path, required=True, help="FILE.csv or FILE.mcap")
    cap.add_argument("--arm", action="store_true", help="arm the board for the capture (heartbeats sent)")
    cap.add_argument("--live", action=argparse.BooleanOptionalAction, default=None,
                     help="live view of the latest values (default: when stderr is a terminal)")
    cap.add_argument("--json", action="store_true", help="print the summary as JSON")
    cap.set_defaults(func=run_capture)
    plot = actions.add_parser("plot", help="plot a capture with the paper's panels")
    plot.add_argument("file", type=Path, help="a .csv or .mcap capture")
    plot.add_argument("--out", type=Path, help="PNG path (default: FILE with .png)")
    plot.add_argument("--torque-limit", type=float, default=None, help="dashed bound [N m] (default: manifest)")
    plot.set_defaults(func=run_plot)


def run_capture(args: argparse.Namespace) -> int:
    from kappa.host.telemetry_capture import FaultLog, OverrunCount, capture, capture_metadata

    if not 0.0 < args.duration <= 24 * 3600:
        raise KappaError(f"--duration {args.duration:g} s: allowed 0 < duration <= 86400")
    if args.out.suffix.lower() not in (".csv", ".mcap"):
        raise KappaError(f"--out {args.out}: the capture file must end in .csv or .mcap")
    live = sys.stderr.isatty() if args.live is None else args.live
    with open_board(args, realtime=True) as board:
        hello = board.hello()
        summary = capture(board, args.out, args.duration, capture_metadata(board, hello), arm=args.arm, live=live)
    if args.json:
        print_json({"file": str(args.out), **summary})
    else:
        print(f"{args.out}: {summary['frames']} frames in {summary['duration_s']} s, "
              f"{summary['lost_frames']} lost in {summary['gaps']} gaps")
    raised = FaultLog.parse(summary["faults"])
    for line in raised:
        print(f"kappa telemetry capture: the board raised {line}", file=sys.stderr)
    missed = OverrunCount.warning(summary)
    if missed:
        print(f"kappa telemetry capture: warning: {missed}", file=sys.stderr)
    return 3 if raised else 0


def run_plot(args: argparse.Namespace) -> int:
    from kappa.host.board import load_manifest
    from kappa.host.telemetry_plot import plot_capture

    limit = args.torque_limit
    if limit is None:
        limit = next(p["max"] for p in load_manifest()["parameters"] if p["name"] == "torque_limit")
    out = plot_capture(args.file, args.out or args.file.with_suffix(".png"), limit)
    print(out)
    return 0
