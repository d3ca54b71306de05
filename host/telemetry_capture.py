"""Capture the board's telemetry stream into a file, with a live view of the latest values.

Every frame the board sends carries the board's sequence number (one counter for all message
kinds), so lost frames are counted exactly from the gaps, whatever kind was lost. The file is
written as frames arrive: a capture that is interrupted or killed still leaves a readable file.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from kappa.codegen import protocol as proto
from kappa.host.board import Board
from kappa.host.protocol import Frame
from kappa.host.telemetry_log import CaptureWriter

LIVE_REFRESH_HZ = 4.0
DRAIN_S = 0.1  # after the capture: read what was already in flight, at most this long (a stream never ends)


def capture_metadata(board: Board, hello) -> dict[str, str]:
    """Spec, firmware and parameter values at the start of the capture, for the file."""
    meta = {f"board.{k}": str(v) for k, v in hello.to_json().items()}
    for p in board.param_list():
        meta[f"param.{p.name}"] = repr(p.value)
    meta["manifest.spec_hash"] = board.manifest["spec"]["hash"]
    return meta


class FaultLog:
    """The fault bits telemetry frames raise during a capture, each with the board time of the
    first frame that shows it: a capture that armed the board says when and why it disarmed."""

    FAULTS = tuple(c for c in proto.STATE.codes if c.name.startswith("fault_"))

    def __init__(self) -> None:
        self.raised: dict[str, int] = {}   # fault name -> t_ms of the first frame with it
        self._before: int | None = None    # the fault bits of the first frame

    def see(self, state: int, t_ms: float) -> None:
        if self._before is None:
            self._before = state
        for c in self.FAULTS:
            if state & c.value and not self._before & c.value and c.name not in self.raised:
                self.raised[c.name] = int(t_ms)

    def summary(self) -> str:
        """'fault_range@1234ms ...' in the order raised, or 'none'."""
        return " ".join(f"{n}@{t}ms" for n, t in self.raised.items()) or "none"

    @staticmethod
    def items(summary: str) -> list[tuple[str, int]]:
        """(fault name, t_ms) of a summary string, in the order raised."""
        pairs = (item.removesuffix("ms").split("@") for item in summary.split() if item != "none")
        return [(name, int(t_ms)) for name, t_ms in pairs]

    @classmethod
    def parse(cls, summary: str) -> list[str]:
        """A summary's faults, one line each: name, board time and what the fault means."""
        docs = {c.name: c.doc for c in cls.FAULTS}
        return [f"{name} at t = {t_ms / 1000:.3f} s (board time): {docs.get(name, '?')}"
                for name, t_ms in cls.items(summary)]


class OverrunCount:
    """Control periods the board missed during a capture: how far the telemetry's `overruns`
    counter (u16, since boot, wrapping) moved from the first frame to the last. A missed period
    means the loop ran slower than the Ts its ESO and gains were computed for."""

    FIELD = "overruns"

    def __init__(self) -> None:
        self.first: int | None = None
        self.last: int | None = None

    def see(self, values: dict[str, float]) -> None:
        if self.FIELD in values:
            self.last = int(values[self.FIELD])
            if self.first is None:
                self.first = self.last

    @staticmethod
    def missed(first: int, last: int) -> int:
        """Periods missed between two readings of the counter (one wrap at most apart)."""
        return (int(last) - int(first)) & 0xFFFF

    @property
    def count(self) -> int | None:
        """None: the telemetry has no overrun counter (or no frame arrived)."""
        if self.first is None or self.last is None:
            return None
        return self.missed(self.first, self.last)

    def summary(self) -> str:
        return "n/a" if self.count is None else str(self.count)

    @staticmethod
    def warning(summary: dict[str, str]) -> str | None:
        """The line to print for a summary whose capture missed periods, else None."""
        n = summary.get("overruns", "n/a")
        if n in ("n/a", "0"):
            return None
        return (f"the board missed {n} control period{'s' if n != '1' else ''} during the capture: a period's "
                "work outlasted Ts, so the loop ran slower than the ESO and gains assume (a longer "
                "sample_time, or `kappa bench` for the step's cycles)")


def capture(board: Board, path: Path, duration_s: float | None, metadata: dict[str, str], arm: bool = False,
            live: bool = False, until: Callable[[], bool] | None = None) -> dict[str, str]:
    """Record telemetry into `path` (.csv or .mcap) for `duration_s` wall seconds, or until
    `until()` is true; returns the summary (frames, gaps, lost frames, `faults`: the fault bits
    raised during the capture, FaultLog.summary, and `overruns`: the control periods the board
    missed meanwhile, OverrunCount.summary)."""
    fields = list(board.layout.names)
    writer = CaptureWriter(path, fields, metadata)
    start = time.monotonic()
    latest: dict[str, float] = {}
    faults = FaultLog()
    overruns = OverrunCount()

    def on_frame(f: Frame) -> None:
        if f.name == "telemetry":
            values = board.layout.decode(f["record"])
            latest.update(values)
            writer.write(time.monotonic() - start, f.seq, values)
            faults.see(f["state"], values.get("t_ms", 0.0))
            overruns.see(values)
        else:
            writer.skip(f.seq)

    def done() -> bool:
        if until is not None:
            return until()
        return time.monotonic() - start >= duration_s

    board.frame_listeners.append(on_frame)
    view = _LiveView(fields, latest, writer, faults, overruns) if live else None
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
        summary = writer.close({"duration_s": f"{time.monotonic() - start:.3f}", "faults": faults.summary(),
                                "overruns": overruns.summary()})
    return summary


class _LiveView:
    """A rich table of the latest value of each field, the frame rate, the gaps, the faults and
    the missed periods so far."""

    def __init__(self, fields: list[str], latest: dict[str, float], writer: CaptureWriter, faults: FaultLog,
                 overruns: OverrunCount) -> None:
        from rich.live import Live

        self.fields, self.latest, self.writer, self.faults, self.overruns = fields, latest, writer, faults, overruns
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
        table.add_row("faults raised", self.faults.summary())
        table.add_row("periods missed", self.overruns.summary())
        return table

    def refresh(self, elapsed: float) -> None:
        if elapsed >= self._next:
            self.live.update(self._table(elapsed))
            self._next = elapsed + 1.0 / LIVE_REFRESH_HZ

    def stop(self) -> None:
        self.live.stop()
