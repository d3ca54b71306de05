"""One dashboard: the board's session, its recordings, its guard and its web server together.

`kappa dashboard` runs the server in the main thread (`run_forever`); a program that embeds it runs
it in a thread (`start` ... `stop`, or `with Dashboard(...)`).
"""

from __future__ import annotations

from pathlib import Path

from kappa.host.board import Board
from kappa.host.dashboard.guard import Guard, is_loopback
from kappa.host.dashboard.recorder import Recordings
from kappa.host.dashboard.server import DashboardServer, bind
from kappa.host.dashboard.session import BoardSession

DEFAULT_HTTP_PORT = 8000


class Dashboard:
    """board: an open, checked Board (its manifest set); host, port: where to listen (port 0:
    any free port); record_dir: where recordings go (None: no recording)."""

    def __init__(self, board: Board, host: str = "127.0.0.1", port: int = DEFAULT_HTTP_PORT,
                 record_dir: Path | str | None = ".", port_label: str = "", foxglove_port: int | None = None) -> None:
        self.board = board
        self.sock = bind(host, port)
        self.guard = Guard(host, self.sock.getsockname()[1])
        hello = board.hello()
        self.session = BoardSession(board, hello, Recordings(Path(record_dir)) if record_dir is not None else None,
                                    port=port_label or board.transport.url)
        self.server = DashboardServer(self.session, self.guard, self.sock)
        self.foxglove = None
        if foxglove_port is not None:
            from kappa.host.dashboard.foxglove_bridge import FoxgloveBridge

            self.foxglove = FoxgloveBridge(self.session, host, foxglove_port)

    @property
    def url(self) -> str:
        return self.guard.url

    @property
    def loopback(self) -> bool:
        return is_loopback(self.guard.host)

    def start(self) -> "Dashboard":
        self.session.start()
        try:
            self.server.start()
        except BaseException:
            self.stop()
            raise
        return self

    def run_forever(self) -> None:
        """Serve in this thread until Ctrl-C or SIGTERM (uvicorn's handlers), then stop."""
        self.session.start()
        try:
            self.server.run()
        finally:
            self.stop()

    def stop(self) -> None:
        """Disarm, finish a recording, stop serving; the board's link stays open (its owner closes it)."""
        try:
            self.session.stop()            # first: DISARM while the link is surely still there
        finally:
            try:
                self.server.stop()
            finally:
                if self.foxglove is not None:
                    self.foxglove.stop()

    def __enter__(self) -> "Dashboard":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
