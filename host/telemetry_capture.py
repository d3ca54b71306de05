"""Capture the board's telemetry stream into a file, with a live view of the latest values.

Every frame the board sends carries the board's sequence number (one counter for all message
kinds), so lost frames are counted exactly from the gaps, whatever kind was lost. The file is
written as frames arrive: a capture that is interrupted or killed still leaves a readable file.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from host.board import Board
from host.protocol import Frame
from host.telemetry_log import CaptureWriter

LIVE_REFRESH_HZ = 4.0
DRAIN_S = 0.1  # after the capture: read what was already in flight, at most this long (a stream never ends)


def capture_metadata(board: Board, hello) -> dict[str, str]:
    """Spec, firmware and parameter values at the start of the capture, for the file."""
    meta = {f"board.{k}": str(v) for k, v in hello.to_json().items()}
    for p in board.param_list():
        meta[f"param.{p.name}"] = repr(p.value)
    meta["manifest.spec_hash"] = board.manifest["spec"]["hash"]
    return meta


def capture(board: Board, path: Path, duration_s: float | None, metadata: dict[str, str], arm: bool = False,
            live: bool = False, until: Callable[[], bool] | None = None) -> dict[str, str]:
    """Record telemetry into `path` (.csv or .mcap) for `duration_s` wall seconds, or until
    `until()` is true; returns the summary (frames, gaps, lost frames)."""
    fields = list(board.layout.names)
    writer = CaptureWriter(path, fields, metadata)
    start = time.monotonic()
    latest: dict[str, float] = {}

    def on_frame(f: Frame) -> None:
        if f.name == "telemetry":
            values = board.layout.decode(f["record"])
            latest.update(values)
            writer.write(time.monotonic() - start, f.seq, values)
        else:
            writer.skip(f.seq)

    def done() -> bool:
        if until is not None:
            return until()
        return time.monotonic() - start >= duration_s

    board.frame_listeners.append(on_frame)
    view = _LiveView(fields, latest, writer) if live else None
    try:
        if arm:
            board.arm()
        while not done():
            board.pump(0.01, keepalive=arm)
            board.telemetry_frames.clear()  # the listener has them
            if view:
                view.refresh(time.monotonic() - start)
        if arm:
            board.disarm()
        drain_until = time.monotonic() + DRAIN_S
        while time.monotonic() < drain_until and board.pump(0.02):  # what was already on its way
            board.telemetry_frames.clear()
    finally:
        board.frame_listeners.remove(on_frame)
        if view:
            view.stop()
        summary = writer.close({"duration_s": f"{time.monotonic() - start:.3f}"})
    return summary


class _LiveView:
    """A rich table of the latest value of each field, the frame rate and the gaps so far."""

    def __init__(self, fields: list[str], latest: dict[str, float], writer: CaptureWriter) -> None:
        from rich.live import Live

        self.fields, self.latest, self.writer = fields, latest, writer
        self._next = 0.0
        self.live = Live(self._table(0.0), refresh_per_second=LIVE_REFRESH_HZ, transient=True)
        self.live.start()

    def _table(self, elapsed: float):
        from rich.table import Table

        table = Table(title=f"telemetry: {self.writer.count} frames, {self.writer.gaps.lost} lost")
        table.add_column("field")
        table.add_column("latest", justify="right")
        for name in self.fields:
            table.add_row(name, f"{self.latest[name]:.6g}" if name in self.latest else "-")
        rate = self.writer.count / elapsed if elapsed > 0 else 0.0
        table.add_row("rate [Hz]", f"{rate:.1f}")
        return table

    def refresh(self, elapsed: float) -> None:
        if elapsed >= self._next:
            self.live.update(self._table(elapsed))
            self._next = elapsed + 1.0 / LIVE_REFRESH_HZ

    def stop(self) -> None:
        self.live.stop()
