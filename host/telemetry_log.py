"""Telemetry capture files: CSV (PlotJuggler, pandas) and MCAP (Foxglove, PlotJuggler).

A capture is a sequence of decoded telemetry frames, each with the board's sequence number, and
metadata (spec hash, firmware version, parameter values). Both writers are safe against being
killed: CSV is flushed line by line, MCAP is written unchunked and flushed per message, so any
prefix of the file is readable; the readers here tolerate a truncated tail. Sequence gaps are
counted while writing and stored at the end (and can always be recomputed from the seq column).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from kappa.codegen.errors import KappaError

SCHEMA_NAME = "kappa.Telemetry"
TOPIC = "/kappa/telemetry"


class CaptureFileError(KappaError):
    """A capture file that cannot be written or read."""


class GapCounter:
    """Counts frames lost between received sequence numbers (modulo `modulus`, wrap-around safe)."""

    def __init__(self, modulus: int = 256) -> None:
        self.modulus = modulus
        self.last: int | None = None
        self.gaps = 0  # number of places where frames went missing
        self.lost = 0  # number of frames missing in total

    def feed(self, seq: int) -> int:
        """Record `seq`; return how many frames were lost just before it."""
        lost = 0
        if self.last is not None:
            lost = (seq - self.last - 1) % self.modulus
            if lost:
                self.gaps += 1
                self.lost += lost
        self.last = seq
        return lost


@dataclass
class Capture:
    """A capture read back: metadata, per-field arrays, and the gap summary."""

    fields: list[str]
    metadata: dict[str, str]
    columns: dict[str, np.ndarray]
    summary: dict[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.columns["seq"]) if "seq" in self.columns else 0


class CaptureWriter:
    """Writes frames to `path` (.csv or .mcap) as they arrive; `close(summary)` adds the summary."""

    def __init__(self, path: Path, fields: list[str], metadata: dict[str, str]) -> None:
        self.path, self.fields, self.metadata = Path(path), list(fields), dict(metadata)
        self.gaps = GapCounter()
        self.count = 0
        suffix = self.path.suffix.lower()
        if suffix not in (".csv", ".mcap"):
            raise CaptureFileError(f"{self.path}: the capture file must end in .csv or .mcap")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "w" if suffix == ".csv" else "wb", newline="" if suffix == ".csv" else None)
        except OSError as exc:
            raise CaptureFileError(f"cannot write {self.path}: {exc.strerror}") from None
        self._mcap = suffix == ".mcap"
        if self._mcap:
            self._open_mcap()
        else:
            self._open_csv()

    # ----------------------------------------------------------------- CSV
    def _open_csv(self) -> None:
        for key, value in self.metadata.items():
            self._fh.write(f"# {key}: {value}\n")
        self._csv = csv.writer(self._fh)
        self._csv.writerow(["t_host_s", "seq", *self.fields])
        self._fh.flush()

    # ----------------------------------------------------------------- MCAP
    def _open_mcap(self) -> None:
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(self._fh, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile="", library="kappa")
        schema = {
            "type": "object",
            "properties": {"seq": {"type": "integer"}, **{f: {"type": "number"} for f in self.fields}},
        }
        schema_id = self._writer.register_schema(SCHEMA_NAME, "jsonschema", json.dumps(schema).encode())
        self._channel = self._writer.register_channel(TOPIC, "json", schema_id)
        self._writer.add_metadata("kappa", {k: str(v) for k, v in self.metadata.items()})
        self._fh.flush()

    # ----------------------------------------------------------------- frames
    def skip(self, seq: int) -> None:
        """A frame of another kind from the same sender: not written, but it is no gap."""
        self.gaps.feed(seq)

    def write(self, t_host_s: float, seq: int, values: dict[str, float]) -> None:
        self.gaps.feed(seq)
        self.count += 1
        if self._mcap:
            record = {"seq": seq, **{f: float(values[f]) for f in self.fields}}
            stamp = int(t_host_s * 1e9)
            self._writer.add_message(self._channel, log_time=stamp, data=json.dumps(record).encode(),
                                     publish_time=stamp, sequence=seq)
        else:
            self._csv.writerow([f"{t_host_s:.6f}", seq, *(repr(float(values[f])) for f in self.fields)])
        self._fh.flush()

    def summary(self) -> dict[str, str]:
        return {"frames": str(self.count), "gaps": str(self.gaps.gaps), "lost_frames": str(self.gaps.lost)}

    def close(self, extra: dict[str, str] | None = None) -> dict[str, str]:
        summary = {**self.summary(), **(extra or {})}
        if self._mcap:
            self._writer.add_metadata("capture_summary", summary)
            self._writer.finish()
        else:
            for key, value in summary.items():
                self._fh.write(f"# {key}: {value}\n")
        self._fh.close()
        return summary


def read_capture(path: Path) -> Capture:
    """Read a .csv or .mcap capture, also one whose writer was killed mid-way."""
    path = Path(path)
    if not path.is_file():
        raise CaptureFileError(f"no such capture file: {path}")
    try:
        if path.suffix.lower() == ".mcap":
            return _read_mcap(path)
        if path.suffix.lower() == ".csv":
            return _read_csv(path)
    except CaptureFileError:
        raise
    except Exception as exc:  # a damaged file: say so in one line
        raise CaptureFileError(f"{path}: not a readable capture ({type(exc).__name__}: {exc})") from None
    raise CaptureFileError(f"{path}: a capture file ends in .csv or .mcap")


def _columns(fields: list[str], rows: Iterable[dict[str, float]]) -> dict[str, np.ndarray]:
    rows = list(rows)
    return {f: np.array([r[f] for r in rows], dtype=float) for f in fields}


def _read_csv(path: Path) -> Capture:
    metadata, summary, lines = {}, {}, []
    header_seen = False
    for line in path.read_text().splitlines():
        if line.startswith("# "):
            key, _, value = line[2:].partition(": ")
            (summary if header_seen else metadata)[key] = value   # the summary follows the rows
        elif line:
            header_seen = True
            lines.append(line)
    if not lines:
        raise CaptureFileError(f"{path}: no header row")
    reader = csv.DictReader(io.StringIO("\n".join(lines)))
    fields = [f for f in reader.fieldnames if f not in ("t_host_s", "seq")]
    rows = []
    for row in reader:
        try:
            rows.append({k: float(v) for k, v in row.items()})
        except (TypeError, ValueError):
            break  # a truncated last line
    return Capture(fields, metadata, _columns(["t_host_s", "seq", *fields], rows), summary)


def _read_mcap(path: Path) -> Capture:
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    metadata, summary, rows, fields = {}, {}, [], None
    with open(path, "rb") as fh:
        try:
            for record in StreamReader(fh, skip_magic=False).records:
                if isinstance(record, Metadata):
                    (summary if record.name == "capture_summary" else metadata).update(record.metadata)
                elif isinstance(record, Schema) and fields is None:
                    props = json.loads(record.data)["properties"]
                    fields = [k for k in props if k != "seq"]
                elif isinstance(record, Message):
                    msg = json.loads(record.data)
                    rows.append({"t_host_s": record.log_time * 1e-9, **msg})
                elif isinstance(record, Channel):
                    continue
        except (McapError, EOFError, ValueError, json.JSONDecodeError):
            pass  # truncated tail: keep every complete record before it
    if fields is None:
        raise CaptureFileError(f"{path}: no telemetry schema in the file")
    return Capture(fields, metadata, _columns(["t_host_s", "seq", *fields], rows), summary)
