"""`kappa dashboard --port P [--http 8000]`: a live web page for one board (host/dashboard).

    kappa dashboard --port sim --plant          # the emulated board with the plant on its pins
    kappa dashboard --port /dev/ttyACM0 --http 8080

prints the URL to open (with its token). The page plots the telemetry live, sets every parameter
with the board's answer (the value applied, or the reason it refused), arms and disarms, sets the
reference, shows faults, reboots, missed periods, duty saturation and lost frames, and records
the same MCAP or CSV as `kappa telemetry capture`. It listens on 127.0.0.1 unless --host says
otherwise; while a page is open its life signs are the board's heartbeat, so closing the page
disarms the board within its heartbeat_timeout.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from kappa.host.commands.common import UsageError, add_port_arguments, number, open_board, warn

DEFAULT_HTTP = 8000
DEFAULT_FOXGLOVE = 8765


def register(sub) -> None:
    parser = sub.add_parser("dashboard", help="a live web page for one board: plots, sliders, arm, record",
                            description=__doc__.splitlines()[0], epilog=__doc__.split("\n\n", 2)[2],
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    add_port_arguments(parser)
    parser.add_argument("--http", type=number(0, 65535, integer=True), default=DEFAULT_HTTP,
                        help=f"TCP port of the page (default {DEFAULT_HTTP}; 0: any free port, printed)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1, this machine only; another address lets"
                             " anyone who reaches it and has the URL's token drive the motor)")
    parser.add_argument("--record-dir", type=Path, default=Path("."),
                        help="folder for the recordings made from the page (default: the current folder)")
    parser.add_argument("--foxglove", type=number(0, 65535, integer=True), nargs="?", const=DEFAULT_FOXGLOVE,
                        default=None, metavar="PORT",
                        help=f"also stream the live data over the Foxglove WebSocket protocol on PORT (default"
                             f" {DEFAULT_FOXGLOVE}), read-only, on the same address")
    parser.add_argument("--duration", type=number(0, open_min=True, unit="s"), default=None,
                        help="stop after this many seconds (default: until Ctrl-C)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kappa.host.dashboard.app import Dashboard
    from kappa.host.dashboard.guard import is_loopback
    from kappa.host.outputs import check_destination

    if args.host in ("0.0.0.0", "::", ""):
        raise UsageError(f"--host {args.host!r}: give the one address the browser will use (the page accepts"
                         " requests for that address only)")
    check_destination(args.record_dir, "--record-dir", "dir")
    with open_board(args, realtime=True) as board:
        dashboard = Dashboard(board, args.host, args.http, args.record_dir, port_label=args.port,
                              foxglove_port=args.foxglove)
        if not is_loopback(args.host):
            warn(args, f"listening on {args.host}, not this machine alone: anyone who reaches it with the URL's"
                       " token can arm the motor")
        extra = f"; Foxglove WebSocket on ws://{args.host}:{dashboard.foxglove.port}" if dashboard.foxglove else ""
        print(f"kappa dashboard: open {dashboard.url}  (board {args.port}, recordings into"
              f" {args.record_dir.resolve()}{extra}); Ctrl-C stops it", flush=True)
        if args.duration is not None:
            timer = threading.Timer(args.duration, lambda: setattr(dashboard.server.server, "should_exit", True))
            timer.daemon = True
            timer.start()
        dashboard.run_forever()
        link_error = dashboard.session.link_error
    if link_error:
        print(f"kappa dashboard: error: {link_error}", file=sys.stderr)
        return 1
    print("kappa dashboard: stopped", flush=True)
    return 0
