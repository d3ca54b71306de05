"""`kappa telemetry capture|plot`: record the board's telemetry to CSV or MCAP, and plot a capture."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from kappa.host.commands.common import UsageError, add_port_arguments, number, open_board, print_json, warn

CAPTURE_EPILOG = """\
The file is written under a temporary name beside FILE and renamed when the capture ends (also
on Ctrl-C or SIGTERM, which end it early and keep what was recorded). It holds the state bits of
every frame and the events in time order: a reboot, a fault, a parameter change, arm, disarm.

exit status: 0 done; 3 the capture is complete, but the board raised a fault or rebooted during
it (each is named on stderr, and in the summary's 'fault_list' and 'reboot_list'); 1 the link
failed (what was recorded is kept); 2 a bad argument. Missed control periods are a warning on
stderr and the summary's 'overruns'; requests the host had to send again are its 'retries'.
"""


def register(sub) -> None:
    parser = sub.add_parser("telemetry", help="capture the board's telemetry, or plot a capture")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    cap = actions.add_parser("capture", help="record telemetry into FILE.csv or FILE.mcap", epilog=CAPTURE_EPILOG,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
    add_port_arguments(cap)
    cap.add_argument("--duration", type=number(0, 86400, open_min=True, unit="s"), default=10.0,
                     help="seconds to record (default 10)")
    cap.add_argument("--out", type=Path, required=True, help="FILE.csv or FILE.mcap")
    cap.add_argument("--arm", action="store_true", help="arm the board for the capture (heartbeats sent)")
    cap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE[@SECONDS]", dest="set_at",
                     help="set a parameter during the capture, SECONDS after its start (default 0; repeatable):"
                          " the change is an event in the file")
    cap.add_argument("--inject", action="append", default=[], metavar="ACTION@SECONDS",
                     help="a failsafe test during the capture: DEBUG hang (the watchdog resets the board),"
                          " poison (a NaN fault) or stall (missed periods) at SECONDS (repeatable)")
    cap.add_argument("--live", action=argparse.BooleanOptionalAction, default=None,
                     help="live view of the latest values (default: when stderr is a terminal)")
    cap.add_argument("--json", action="store_true", help="print the summary as JSON")
    cap.set_defaults(func=run_capture)
    plot = actions.add_parser("plot", help="plot a capture with the paper's panels")
    plot.add_argument("file", type=Path, help="a .csv or .mcap capture")
    plot.add_argument("--out", type=Path, help="PNG path (default: FILE with .png)")
    plot.add_argument("--torque-limit", type=number(0, unit="N m"), default=None,
                      help="dashed bound [N m] (default: the torque_limit in force, from the capture itself)")
    plot.set_defaults(func=run_plot)


def _at(text: str, option: str) -> tuple[str, float]:
    what, sep, when = text.rpartition("@")
    if not sep:
        return text, 0.0
    try:
        seconds = float(when)
    except ValueError:
        seconds = float("nan")
    if not 0.0 <= seconds <= 86400:   # also refuses nan
        raise UsageError(f"{option} {text!r}: the time after @ is a number of seconds, 0 <= SECONDS <= 86400")
    return what, seconds


def schedule_from(args: argparse.Namespace) -> list:
    """--set and --inject as the capture's schedule, checked before the board is opened."""
    from kappa.codegen import protocol
    from kappa.host.telemetry_capture import Scheduled

    items = []
    for text in args.set_at:
        what, seconds = _at(text, "--set")
        name, sep, value = what.partition("=")
        try:
            number_value = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            raise UsageError(f"--set {text!r}: NAME=VALUE[@SECONDS], for instance torque_limit=0.5@2")
        if not math.isfinite(number_value):
            raise UsageError(f"--set {text!r}: the value must be a finite number")
        items.append(Scheduled(seconds, "set", name.strip(), number_value))
    actions = [c.name for c in protocol.DEBUG_ACTIONS.codes]
    for text in args.inject:
        action, seconds = _at(text, "--inject")
        if action not in actions:
            raise UsageError(f"--inject {text!r}: ACTION@SECONDS with ACTION one of {', '.join(actions)}")
        items.append(Scheduled(seconds, "debug", action))
    for item in items:
        if item.at_s > args.duration:
            raise UsageError(f"{item.describe()} at {item.at_s:g} s: after the capture's end ({args.duration:g} s)")
    return items


@contextmanager
def _sigterm_stops():
    """SIGTERM ends the capture as Ctrl-C does (the file is finished and kept)."""
    def stop(*_):
        raise KeyboardInterrupt
    try:
        previous = signal.signal(signal.SIGTERM, stop)
    except ValueError:             # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_capture(args: argparse.Namespace) -> int:
    from kappa.host.outputs import check_destination
    from kappa.host.telemetry_capture import (FaultLog, OverrunCount, SaturationCount, capture, capture_metadata,
                                              reboot_line)

    if args.out.suffix.lower() not in (".csv", ".mcap"):
        raise UsageError(f"--out {args.out}: the capture file must end in .csv or .mcap")
    check_destination(args.out, "--out", "file")
    schedule = schedule_from(args)
    live = sys.stderr.isatty() if args.live is None else args.live
    started = time.time() - 1.0          # file times are coarse on some file systems
    with _sigterm_stops(), open_board(args, realtime=True) as board:
        for item in schedule:
            if item.kind == "set":
                board.param_id(item.name)     # an unknown name: refused before the capture starts
        hello = board.hello()
        if not live:
            print(f"kappa telemetry capture: recording {args.duration:g} s into {args.out}"
                  f"{' (armed)' if args.arm else ''}; Ctrl-C ends it early and keeps the file",
                  file=sys.stderr, flush=True)
        meta = capture_metadata(board, hello)
        try:
            summary = capture(board, args.out, args.duration, meta, arm=args.arm, live=live, schedule=schedule)
        except Exception:
            if args.out.exists() and args.out.stat().st_mtime >= started:
                warn(args, f"the capture stopped early; {args.out} holds what was recorded until then")
            raise
    if args.json:
        print_json({"file": str(args.out), **summary})
    else:
        print(f"{args.out}: {summary['frames']} frames in {summary['duration_s']:g} s, "
              f"{summary['lost_frames']} lost in {summary['gaps']} gaps, {summary['events']} events")
    for r in summary["reboot_list"]:
        print(f"kappa telemetry capture: {reboot_line(r)}", file=sys.stderr)
    for f in summary["fault_list"]:
        print(f"kappa telemetry capture: the board raised {FaultLog.describe(f['fault'], f['t_ms'])}", file=sys.stderr)
    for line in summary["warnings"]:
        warn(args, line)
    missed = OverrunCount.warning(summary)
    if missed:
        warn(args, missed)
    saturated = SaturationCount.warning(summary)
    if saturated:
        warn(args, saturated)
    if summary["retries"]:
        warn(args, f"{summary['retries']} request(s) had to be sent again (answers lost on the link)")
    if summary["interrupted"]:
        warn(args, f"interrupted: {args.out} holds the first {summary['duration_s']:g} s")
    return 3 if summary["fault_list"] or summary["reboot_list"] else 0


def run_plot(args: argparse.Namespace) -> int:
    from kappa.host.outputs import Outputs
    from kappa.host.progress import step
    from kappa.host.telemetry_log import read_capture
    from kappa.host.telemetry_plot import plot_capture, problem_lines

    out = args.out or args.file.with_suffix(".png")
    if out.resolve() == args.file.resolve():
        raise UsageError(f"--out {out}: that is the capture itself")
    with Outputs() as outputs:
        png = outputs.file(out, "--out")
        cap = read_capture(args.file)
        for line in problem_lines(cap, args.file):
            warn(args, line)
        spec_name = cap.metadata.get("manifest.spec_name") or cap.metadata.get("board.spec_name")
        title = f"telemetry: {args.file.name}" + (f" ({spec_name})" if spec_name else "")
        with step("kappa telemetry plot", f"plotting {len(cap)} frames"):
            plot_capture(cap, png, args.torque_limit, title=title)
    print(out)
    return 0
