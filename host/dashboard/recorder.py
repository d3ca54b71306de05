"""Record and stop from the dashboard: the same file `kappa telemetry capture` writes.

A recording is a `CaptureWriter` (host.telemetry_log) with the metadata of
`capture_metadata` (spec, firmware, units, the parameters at the start) and its own
`BoardWatch` (host.telemetry_capture), fed every frame and every board event exactly as
`capture()` feeds them: the telemetry frames with their state bits, the events in time order
(reboot, fault, param, arm, disarm, retry, and a note for a value the board refused), and the
capture's summary at the end. So `kappa telemetry plot` and `read_capture` read it as any
capture. Every frame is recorded: the pages' display decimation does not apply here.

All methods run in the session's board thread (host.dashboard.session).
"""

from __future__ import annotations

import re
import time
from datetime import datetime
from pathlib import Path

from kappa.codegen.errors import KappaError
from kappa.host.board import BOOT_HELLO, Board
from kappa.host.protocol import Frame
from kappa.host.telemetry_capture import BoardWatch, _file_summary, capture_metadata
from kappa.host.telemetry_log import CaptureWriter

FORMATS = ("mcap", "csv")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,120}$")


class RecordingError(KappaError, ValueError):
    """A recording that cannot start (a bad name or format, one already running)."""


class Recording:
    """One file being written (see the module doc)."""

    def __init__(self, board: Board, path: Path, armed: bool) -> None:
        self.board, self.path = board, path
        meta = capture_metadata(board, board.hello())
        meta["capture.source"] = "kappa dashboard"
        self.start = time.monotonic()
        self.start_epoch_ns = time.time_ns()
        self.writer = CaptureWriter(path, board.manifest["telemetry"], meta, start_epoch_ns=self.start_epoch_ns)
        self.watch = BoardWatch(self.writer, self.clock, lambda: board.in_flight)
        self.watch.params = {k.removeprefix("param."): float(v) for k, v in meta.items() if k.startswith("param.")}
        self.watch.expect_armed = armed          # armed before the recording began: a lost armed bit is news
        self.retries_before = board.retry_count
        self.warnings: list[str] = []
        board.event_listeners.append(self.watch.board_event)

    def clock(self) -> float:
        return time.monotonic() - self.start

    def frame(self, f: Frame, values: dict[str, float] | None) -> None:
        if f.name == "telemetry":
            values = values if values is not None else self.board.layout.decode(f["record"])
            self.watch.telemetry(f, values)          # a reboot it reveals goes before the frame
            self.writer.write(self.clock(), f.seq, values, f["state"])
        else:
            if f.name == "hello" and f["request_seq"] == BOOT_HELLO:
                self.writer.gaps.last = None         # a reset board numbers its frames from 0 again
            self.writer.skip(f.seq)
            if f.name == "counters":
                self.watch.counters_frame(f)

    def close(self, stopped: str | None = None) -> dict:
        if self.watch.board_event in self.board.event_listeners:
            self.board.event_listeners.remove(self.watch.board_event)
        summary = self.writer.close(_file_summary(self.watch, self.clock(), self.board.retry_count - self.retries_before,
                                                  self.warnings, False, stopped=stopped))
        return {**summary, "file": str(self.path)}

    def status(self) -> dict:
        return {"file": str(self.path), "name": self.path.name, "frames": self.writer.count,
                "events": self.writer.event_count, "lost_frames": self.writer.gaps.lost,
                "seconds": round(self.clock(), 1)}


class Recordings:
    """At most one recording at a time, into `directory`; what the session calls per frame."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.current: Recording | None = None
        self.finished: list[dict] = []

    def path_for(self, fmt: str, name: str | None) -> Path:
        if fmt not in FORMATS:
            raise RecordingError(f"format {fmt!r}: a recording is {' or '.join(FORMATS)}")
        if name:
            name = name if name.lower().endswith(f".{fmt}") else f"{name}.{fmt}"
            if not _NAME.match(name) or ".." in name:
                raise RecordingError(f"file name {name!r}: letters, digits, '.', '_' and '-' only (no folders)")
        else:
            name = f"dashboard-{datetime.now():%Y%m%d-%H%M%S}.{fmt}"
        path = self.directory / name
        stem, n = path.stem, 2
        while path.exists():                 # never overwrite an earlier recording
            path = path.with_name(f"{stem}-{n}.{fmt}")
            n += 1
        return path

    def start(self, board: Board, fmt: str, name: str | None, armed: bool) -> dict:
        if self.current is not None:
            raise RecordingError(f"already recording into {self.current.path}: stop it first")
        path = self.path_for(fmt, name)
        self.current = Recording(board, path, armed)
        return self.current.status()

    def stop(self, stopped: str | None = None) -> dict:
        if self.current is None:
            raise RecordingError("no recording is running")
        recording, self.current = self.current, None
        summary = recording.close(stopped)
        self.finished.append(summary)
        return summary

    def stop_all(self, board: Board | None = None, stopped: str | None = None) -> None:
        if self.current is not None:
            self.stop(stopped)

    def frame(self, f: Frame, values: dict[str, float] | None = None) -> None:
        if self.current is not None:
            self.current.frame(f, values)

    def needs_params(self) -> bool:
        return self.current is not None and self.current.watch.needs_params

    def table(self, rows) -> None:
        if self.current is not None and self.current.watch.needs_params:
            self.current.watch.table(rows, self.current.watch.reread_why)

    def note(self, name: str, value: float | None, text: str) -> None:
        if self.current is not None:
            self.current.watch.record("note", name, value, text)

    def status(self) -> dict | None:
        return self.current.status() if self.current is not None else None
