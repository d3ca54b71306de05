"""Telemetry capture files: CSV (PlotJuggler, pandas) and MCAP (Foxglove, PlotJuggler).

A capture is the board's telemetry frames, each with the board's sequence number and state bits,
the events of the capture in time order (a reboot, a fault, a parameter change, arm, disarm),
and metadata (spec, firmware, the parameters at the start, units). Both formats describe
themselves:

- CSV: `# key: value` metadata lines, then a header whose columns carry their units
  (`y [rad]`), then one row per frame and per event in time order: a frame row has the
  numbers and an empty `event` column, an event row has `event` (the kind), `event_name` and
  `event_value` and empty fields; then the summary as `# key: value` lines.
- MCAP: the telemetry on /kappa/telemetry and the events on /kappa/events, JSON messages whose
  JSON schemas carry each field's `unit` and `description`; log and publish times are epoch
  nanoseconds; metadata records "kappa" (at the start) and "capture_summary" (at the end).

The writer writes into a temporary name beside the destination (host.outputs' naming) as frames
arrive, flushed per frame (CSV line by line, MCAP unchunked), and renames it when the capture
closes: a reader never takes a half-written file for a capture, and a capture that is killed
still leaves its temporary file readable up to the last frame.

Reading never drops data silently: a row or record that cannot be read is skipped, counted and
reported with its position (`Capture.problems`), the reader resumes at the next readable row or
MCAP record, and a file that ends without its summary says where it stops. Resuming inside an
MCAP file is written here by hand: the mcap library's readers stop at the first damaged record.
"""

from __future__ import annotations

import csv
import io
import json
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from kappa.codegen.errors import KappaError

SCHEMA_NAME = "kappa.Telemetry"
EVENT_SCHEMA_NAME = "kappa.Event"
TOPIC = "/kappa/telemetry"
EVENT_TOPIC = "/kappa/events"
FORMAT_VERSION = 2
TIME_COLUMN, SEQ_COLUMN, STATE_COLUMN = "t_host_s", "seq", "state"
EVENT_COLUMNS = ("event", "event_name", "event_value")
#: Event kinds (see host.telemetry_capture for when each is recorded).
EVENT_KINDS = ("reboot", "fault", "param", "params", "arm", "disarm", "debug", "retry", "note")

_EVENT_SCHEMA = {
    "type": "object",
    "properties": {
        "kind": {"type": "string", "description": f"what happened: {', '.join(EVENT_KINDS)}"},
        "name": {"type": "string", "description": "the parameter, fault or reset cause it concerns"},
        "value": {"type": ["number", "null"], "description": "the parameter's new value (param events)"},
        "text": {"type": "string", "description": "the event in words"},
        "seq": {"type": ["integer", "null"], "description": "sequence number of the board frame that showed it"},
        "state": {"type": ["integer", "null"], "description": "the board's state bits when it happened"},
        "t_ms": {"type": ["number", "null"], "unit": "ms",
                 "description": "board time (t_ms) of the last telemetry frame before it"},
    },
}


class CaptureFileError(KappaError):
    """A capture file that cannot be written or read."""


class NoCaptureFile(CaptureFileError, LookupError):
    """The capture file named does not exist (a usage error: exit status 2)."""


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


@dataclass(frozen=True)
class Problem:
    """A part of a capture file that could not be read: where (a line and row, or a byte
    range), what was wrong, and how many rows or records it cost."""

    where: str
    what: str
    dropped: int = 1

    def line(self) -> str:
        return f"{self.where}: {self.what}"


@dataclass
class Capture:
    """A capture read back: metadata, per-field arrays (plus t_host_s, seq and, in captures of
    format 2, state), the events, the summary, and what could not be read."""

    fields: list[str]
    metadata: dict[str, str]
    columns: dict[str, np.ndarray]
    summary: dict[str, object] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)
    docs: dict[str, str] = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)
    complete: bool = True       # the file ends with the capture's summary

    def __len__(self) -> int:
        return len(self.columns["seq"]) if "seq" in self.columns else 0

    @property
    def dropped(self) -> int:
        """Rows or records the reader could not read (the problems' total)."""
        return sum(p.dropped for p in self.problems)

    def field_specs(self) -> list[dict]:
        """The fields as CaptureWriter takes them (name, unit, doc)."""
        return [{"name": f, "unit": self.units.get(f, ""), "doc": self.docs.get(f, "")} for f in self.fields]


def _typed(text: object) -> object:
    """A summary value read back from text: an int or float where it is one, else the text."""
    if not isinstance(text, str):
        return text
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            continue
    return text


def _with_unit(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def _split_unit(header: str) -> tuple[str, str]:
    header = header.strip()
    if header.endswith("]") and " [" in header:
        name, _, unit = header[:-1].partition(" [")
        return name, unit
    return header, ""


def _temp_name(path: Path) -> Path:
    from kappa.host.outputs import TMP_MARK

    return path.with_name(f".{path.stem}{TMP_MARK}{os.getpid()}-{time.monotonic_ns() % 10**9}{path.suffix}")


class CaptureWriter:
    """Writes frames and events to `path` (.csv or .mcap) as they arrive, through a temporary
    file renamed to `path` by `close(summary)` (`abort()` removes it instead).

    fields: the telemetry fields in order, as names or as the manifest's dicts (name, unit,
    doc); start_epoch_ns: the wall-clock time of t_host_s = 0 (default: now)."""

    def __init__(self, path: Path, fields: list, metadata: dict[str, str], start_epoch_ns: int | None = None) -> None:
        from kappa.host.outputs import OutputError, check_destination

        self.path = Path(path)
        specs = [f if isinstance(f, dict) else {"name": f} for f in fields]
        self.fields = [f["name"] for f in specs]
        self.units = {f["name"]: f.get("unit", "") for f in specs}
        self.docs = {f["name"]: f.get("doc", "") for f in specs}
        self.start_epoch_ns = time.time_ns() if start_epoch_ns is None else int(start_epoch_ns)
        self.metadata = {**{k: str(v) for k, v in metadata.items()}, "capture.format": str(FORMAT_VERSION),
                         "capture.start_epoch_ns": str(self.start_epoch_ns)}
        self.gaps = GapCounter()
        self.count = 0
        self.event_count = 0
        suffix = self.path.suffix.lower()
        if suffix not in (".csv", ".mcap"):
            raise CaptureFileError(f"{self.path}: the capture file must end in .csv or .mcap")
        try:
            check_destination(self.path, None, "file")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.temp_path = _temp_name(self.path)
            self._fh = open(self.temp_path, "w" if suffix == ".csv" else "wb", newline="" if suffix == ".csv" else None)
        except OutputError as exc:
            raise CaptureFileError(f"cannot write {exc}") from None
        except OSError as exc:
            raise CaptureFileError(f"cannot write {self.path}: {exc.strerror}") from None
        self._closed = False
        self._mcap = suffix == ".mcap"
        if self._mcap:
            self._open_mcap()
        else:
            self._open_csv()

    # ----------------------------------------------------------------- CSV
    def _open_csv(self) -> None:
        for key, value in self.metadata.items():
            self._fh.write(f"# {key}: {_one_line(value)}\n")
        self._csv = csv.writer(self._fh)
        self._csv.writerow([_with_unit(TIME_COLUMN, "s"), SEQ_COLUMN, STATE_COLUMN,
                            *(_with_unit(f, self.units[f]) for f in self.fields), *EVENT_COLUMNS])
        self._fh.flush()

    # ----------------------------------------------------------------- MCAP
    def _open_mcap(self) -> None:
        from mcap.writer import CompressionType, Writer

        from kappa.codegen import protocol as proto

        self._writer = Writer(self._fh, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile="", library="kappa")
        bits = ", ".join(f"{c.name} 0x{c.value:02X}" for c in proto.STATE.codes)
        props = {SEQ_COLUMN: {"type": "integer", "description": "the board's frame sequence number (mod 256)"},
                 STATE_COLUMN: {"type": "integer", "description": f"the board's state bits: {bits}"}}
        for f in self.fields:
            props[f] = {"type": "number", "unit": self.units[f], "description": self.docs[f]}
        schema = {"type": "object", "title": "kappa telemetry frame", "properties": props}
        schema_id = self._writer.register_schema(SCHEMA_NAME, "jsonschema", json.dumps(schema).encode())
        self._channel = self._writer.register_channel(TOPIC, "json", schema_id)
        event_schema = self._writer.register_schema(EVENT_SCHEMA_NAME, "jsonschema", json.dumps(_EVENT_SCHEMA).encode())
        self._event_channel = self._writer.register_channel(EVENT_TOPIC, "json", event_schema)
        self._writer.add_metadata("kappa", self.metadata)
        self._fh.flush()

    def _stamp(self, t_host_s: float) -> int:
        return self.start_epoch_ns + int(round(t_host_s * 1e9))

    # ----------------------------------------------------------------- frames
    def skip(self, seq: int) -> None:
        """A frame of another kind from the same sender: not written, but it is no gap."""
        self.gaps.feed(seq)

    def write(self, t_host_s: float, seq: int, values: dict[str, float], state: int | None = None) -> None:
        self.gaps.feed(seq)
        self.count += 1
        if self._mcap:
            record = {SEQ_COLUMN: seq, STATE_COLUMN: state, **{f: float(values[f]) for f in self.fields}}
            stamp = self._stamp(t_host_s)
            self._writer.add_message(self._channel, log_time=stamp, data=json.dumps(record).encode(),
                                     publish_time=stamp, sequence=seq)
        else:
            self._csv.writerow([f"{t_host_s:.6f}", seq, "" if state is None else state,
                                *(repr(float(values[f])) for f in self.fields), "", "", ""])
        self._fh.flush()

    def event(self, t_host_s: float, kind: str, name: str = "", value: float | None = None, text: str = "",
              seq: int | None = None, state: int | None = None, t_ms: float | None = None) -> None:
        """One event, in time order with the frames (see EVENT_KINDS)."""
        self.event_count += 1
        if self._mcap:
            record = {"kind": kind, "name": name, "value": value, "text": text, "seq": seq, "state": state,
                      "t_ms": t_ms}
            stamp = self._stamp(t_host_s)
            self._writer.add_message(self._event_channel, log_time=stamp, data=json.dumps(record).encode(),
                                     publish_time=stamp, sequence=self.event_count)
        else:
            self._csv.writerow([f"{t_host_s:.6f}", "" if seq is None else seq, "" if state is None else state,
                                *([""] * len(self.fields)), kind, _one_line(name or text),
                                "" if value is None else repr(float(value))])
        self._fh.flush()

    def summary(self) -> dict[str, object]:
        return {"frames": self.count, "gaps": self.gaps.gaps, "lost_frames": self.gaps.lost,
                "events": self.event_count}

    def close(self, extra: dict[str, object] | None = None) -> dict[str, object]:
        """Write the summary, close the file and rename it to `path`; returns the summary."""
        summary = {**self.summary(), **(extra or {})}
        if self._closed:
            return summary
        try:
            if self._mcap:
                self._writer.add_metadata("capture_summary", {k: str(v) for k, v in summary.items()})
                self._writer.finish()
            else:
                for key, value in summary.items():
                    self._fh.write(f"# {key}: {_one_line(str(value))}\n")
            self._fh.close()
            os.replace(self.temp_path, self.path)
        except OSError as exc:
            raise CaptureFileError(f"cannot finish {self.path}: {exc.strerror}; what was captured is in"
                                   f" {self.temp_path}") from None
        finally:
            self._closed = True
        return summary

    def abort(self) -> None:
        """Close and remove the temporary file: nothing is left at `path`."""
        if not self._closed:
            self._closed = True
            try:
                self._fh.close()
            finally:
                self.temp_path.unlink(missing_ok=True)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def read_capture(path: Path) -> Capture:
    """Read a .csv or .mcap capture, also one whose writer was killed mid-way or that was
    damaged afterwards: what cannot be read is in `Capture.problems`."""
    path = Path(path)
    if not path.is_file():
        raise NoCaptureFile(f"no such capture file: {path}")
    try:
        if path.suffix.lower() == ".mcap":
            return _read_mcap(path)
        if path.suffix.lower() == ".csv":
            return _read_csv(path)
    except CaptureFileError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise CaptureFileError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    raise CaptureFileError(f"{path}: a capture file ends in .csv or .mcap")


def _columns(names: list[str], rows: Iterable[dict[str, float]]) -> dict[str, np.ndarray]:
    rows = list(rows)
    return {f: np.array([r.get(f, np.nan) for r in rows], dtype=float) for f in names}


# --------------------------------------------------------------------------- CSV
def _read_csv(path: Path) -> Capture:
    metadata: dict[str, str] = {}
    summary: dict[str, object] = {}
    problems: list[Problem] = []
    rows: list[dict[str, float]] = []
    events: list[dict] = []
    header: list[str] | None = None
    units: dict[str, str] = {}
    text = path.read_bytes().decode("utf-8", errors="replace")
    lines = text.split("\n")
    ends_cleanly = text.endswith("\n")
    if ends_cleanly:
        lines = lines[:-1]
    summary_started = False
    data_rows = 0
    for number, line in enumerate(lines, start=1):
        last = number == len(lines)
        if line.startswith("# "):
            key, _, value = line[2:].partition(": ")
            if header is None:
                metadata[key] = value
            else:
                summary_started = True
                summary[key] = _typed(value)
            continue
        if not line.strip():
            continue
        cells = next(csv.reader([line]))
        if header is None:
            header = []
            for cell in cells:
                name, unit = _split_unit(cell)
                header.append(name)
                units[name] = unit
            if TIME_COLUMN not in header or SEQ_COLUMN not in header:
                raise CaptureFileError(f"{path}: line {number}: not a capture header (no {TIME_COLUMN}, {SEQ_COLUMN})")
            continue
        data_rows += 1
        where = f"line {number} (row {data_rows})"
        if last and not ends_cleanly:          # the writer ends every row with a newline
            problems.append(Problem(where, "the file ends inside this row (the writer was stopped mid-row);"
                                    " skipped"))
            continue
        if summary_started:
            problems.append(Problem(where, "a row after the capture's summary; skipped"))
            continue
        if len(cells) != len(header):
            problems.append(Problem(where, f"{len(cells)} cells where the header has {len(header)}; skipped"))
            continue
        row = dict(zip(header, cells))
        kind = row.get("event", "")
        if kind:
            events.append(_csv_event(row, where, problems))
            continue
        try:
            values = {}
            for name, cell in row.items():
                if name in EVENT_COLUMNS:
                    continue
                if name == STATE_COLUMN and cell == "":
                    values[name] = np.nan
                    continue
                values[name] = float(cell)
        except ValueError:
            problems.append(Problem(where, f"{cell!r} in column {name} is not a number; the row is skipped"))
            continue
        rows.append(values)
    if header is None:
        raise CaptureFileError(f"{path}: no header row")
    complete = bool(summary)
    if not complete:
        problems.append(Problem(f"line {len(lines)}", "the file ends here without the capture's summary: the"
                                " capture was cut off (killed, or the file truncated); what comes before is read",
                                dropped=0))
    fields = [f for f in header if f not in (TIME_COLUMN, SEQ_COLUMN, STATE_COLUMN, *EVENT_COLUMNS)]
    names = [TIME_COLUMN, SEQ_COLUMN, *([STATE_COLUMN] if STATE_COLUMN in header else []), *fields]
    docs = {k.removeprefix("field.").removesuffix(".doc"): v for k, v in metadata.items()
            if k.startswith("field.") and k.endswith(".doc")}
    return Capture(fields, metadata, _columns(names, rows), summary, events,
                   {f: units.get(f, "") for f in [*fields, TIME_COLUMN]}, docs, problems, complete)


def _csv_event(row: dict[str, str], where: str, problems: list[Problem]) -> dict:
    def number(key: str) -> float | None:
        cell = row.get(key, "")
        if cell == "":
            return None
        try:
            return float(cell)
        except ValueError:
            problems.append(Problem(where, f"{cell!r} in column {key} of an event is not a number", dropped=0))
            return None

    t = number(TIME_COLUMN)
    seq, state = number(SEQ_COLUMN), number(STATE_COLUMN)
    return {"t_host_s": t, "kind": row["event"], "name": row.get("event_name", ""), "value": number("event_value"),
            "seq": None if seq is None else int(seq), "state": None if state is None else int(state)}


# --------------------------------------------------------------------------- MCAP
_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = 9            # opcode u8, length u64
_MAX_RECORD = 1 << 24       # no record kappa writes comes near this


def _parse_record(data: bytes, pos: int):
    """(record, end) of the MCAP record at `pos`, or raise ValueError if there is none."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap import records as R

    if pos + _RECORD_HEAD > len(data):
        raise ValueError("the file ends inside a record's header")
    opcode = data[pos]
    (length,) = struct.unpack_from("<Q", data, pos + 1)
    end = pos + _RECORD_HEAD + length
    if length > _MAX_RECORD or end > len(data):
        raise ValueError(f"a record length of {length} bytes runs past the end of the file")
    kinds = {Opcode.HEADER: R.Header, Opcode.FOOTER: R.Footer, Opcode.SCHEMA: R.Schema, Opcode.CHANNEL: R.Channel,
             Opcode.METADATA: R.Metadata, Opcode.DATA_END: R.DataEnd, Opcode.STATISTICS: R.Statistics,
             Opcode.SUMMARY_OFFSET: R.SummaryOffset, Opcode.METADATA_INDEX: R.MetadataIndex,
             Opcode.MESSAGE_INDEX: R.MessageIndex, Opcode.CHUNK_INDEX: R.ChunkIndex,
             Opcode.ATTACHMENT_INDEX: R.AttachmentIndex}
    if opcode != Opcode.MESSAGE and opcode not in kinds:
        raise ValueError(f"opcode 0x{opcode:02X} is no MCAP record kind")
    stream = ReadDataStream(io.BytesIO(data[pos + _RECORD_HEAD:end]))
    try:
        record = R.Message.read(stream, length) if opcode == Opcode.MESSAGE else kinds[opcode].read(stream)
    except Exception as exc:   # the library's parsers raise EndOfFile, struct.error, UnicodeDecodeError
        raise ValueError(f"record 0x{opcode:02X} does not parse ({type(exc).__name__})") from None
    if stream.count != length:
        raise ValueError(f"record 0x{opcode:02X} is {stream.count} bytes, its length says {length}")
    return record, end


def _plausible_message(record, channels: dict, data: bytes, end: int) -> bool:
    """A Message found while resynchronising: its channel is known (or may be, before the
    channels), its data is a JSON object, and the next record starts where it ends."""
    from mcap.records import Message

    if not isinstance(record, Message) or (channels and record.channel_id not in channels):
        return False
    try:
        if not isinstance(json.loads(record.data), dict):
            return False
    except (ValueError, UnicodeDecodeError):
        return False
    if end == len(data) or data[end:end + len(_MAGIC)] == _MAGIC:
        return True
    try:
        _parse_record(data, end)
    except ValueError:
        return False
    return True


def _read_mcap(path: Path) -> Capture:
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema

    data = path.read_bytes()
    if not data.startswith(_MAGIC):
        raise CaptureFileError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    problems: list[Problem] = []
    metadata: dict[str, str] = {}
    summary: dict[str, object] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[tuple[int, Message]] = []          # (byte offset, record)
    pos, data_end = len(_MAGIC), False
    while pos < len(data):
        if data_end and data[pos:pos + len(_MAGIC)] == _MAGIC and pos + len(_MAGIC) == len(data):
            break
        try:
            record, end = _parse_record(data, pos)
        except ValueError as exc:
            if data_end:                 # the summary section is only an index of what came before
                break
            resume = _resync(data, pos + 1, channels)
            if resume is None:
                problems.append(Problem(f"bytes {pos}-{len(data)}", f"{exc}; nothing readable after byte {pos}: the"
                                        " file cannot be trusted past it (cut off, or damaged)", dropped=0))
                break
            problems.append(Problem(f"bytes {pos}-{resume}", f"{resume - pos} bytes that are no readable record"
                                    f" ({exc}); reading resumed at byte {resume}", dropped=0))
            pos = resume
            continue
        if isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Metadata) and not data_end:
            if record.name == "capture_summary":
                summary.update({k: _typed(v) for k, v in record.metadata.items()})
            else:
                metadata.update(record.metadata)
        elif isinstance(record, Message) and not data_end:
            messages.append((pos, record))
        elif isinstance(record, DataEnd):
            data_end = True
        elif isinstance(record, Footer):
            break
        pos = end
    topic_of = {cid: ch.topic for cid, ch in channels.items()}
    telemetry_schema = next((s for s in schemas.values() if s.name == SCHEMA_NAME), None)
    if telemetry_schema is None:
        raise CaptureFileError(f"{path}: no telemetry schema in the file")
    props = json.loads(telemetry_schema.data)["properties"]
    fields = [k for k in props if k not in (SEQ_COLUMN, STATE_COLUMN)]
    units = {k: v.get("unit", "") for k, v in props.items()}
    docs = {k: v.get("description", "") for k, v in props.items()}
    start = _typed(metadata.get("capture.start_epoch_ns", ""))
    if not isinstance(start, int):
        start = next((m.log_time for _, m in messages), 0)
    rows, events = [], []
    last_seq: tuple[int, int] | None = None           # (offset, seq) of the last telemetry record read
    for offset, m in messages:
        topic = topic_of.get(m.channel_id)
        try:
            body = json.loads(m.data)
            if not isinstance(body, dict):
                raise ValueError("not a JSON object")
        except (ValueError, UnicodeDecodeError) as exc:
            problems.append(Problem(f"byte {offset}", f"a {topic or 'message'} record whose data is not JSON"
                                    f" ({type(exc).__name__}); skipped"))
            continue
        t_host = (m.log_time - start) * 1e-9
        if topic == EVENT_TOPIC:
            events.append({"t_host_s": t_host, **body})
        elif topic == TOPIC:
            try:
                row = {TIME_COLUMN: t_host, SEQ_COLUMN: float(body[SEQ_COLUMN]),
                       STATE_COLUMN: np.nan if body.get(STATE_COLUMN) is None else float(body[STATE_COLUMN]),
                       **{f: float(body[f]) for f in fields}}
            except (KeyError, TypeError, ValueError) as exc:
                problems.append(Problem(f"byte {offset}", f"a telemetry record without a number for {exc}; skipped"))
                continue
            rows.append(row)
            last_seq = (offset, int(row[SEQ_COLUMN]))
        else:
            problems.append(Problem(f"byte {offset}", f"a message on an unknown channel {m.channel_id}; skipped"))
    _count_lost_across(problems, messages, topic_of)
    problems.sort(key=lambda p: int(p.where.split()[1].split("-")[0]))   # in the file's order
    complete = bool(summary)
    if not complete:
        problems.append(Problem(f"byte {pos}", "the file ends here without the capture's summary: the capture"
                                " was cut off (killed, or the file truncated); what comes before is read", dropped=0))
    has_state = STATE_COLUMN in props
    names = [TIME_COLUMN, SEQ_COLUMN, *([STATE_COLUMN] if has_state else []), *fields]
    return Capture(fields, metadata, _columns(names, rows), summary, events,
                   {f: units.get(f, "") for f in fields} | {TIME_COLUMN: "s"}, docs, problems, complete)


def _resync(data: bytes, start: int, channels: dict) -> int | None:
    """The first offset at or after `start` where a plausible record begins (see
    _plausible_message; a Metadata or DataEnd record that parses exactly also counts)."""
    from mcap.opcode import Opcode
    from mcap.records import DataEnd, Metadata

    for pos in range(start, len(data) - _RECORD_HEAD):
        opcode = data[pos]
        if opcode not in (Opcode.MESSAGE, Opcode.METADATA, Opcode.DATA_END):
            continue
        try:
            record, end = _parse_record(data, pos)
        except ValueError:
            continue
        if opcode == Opcode.MESSAGE and _plausible_message(record, channels, data, end):
            return pos
        if isinstance(record, (Metadata, DataEnd)):
            return pos
    return None


def _count_lost_across(problems: list[Problem], messages: list, topic_of: dict) -> None:
    """For each damaged byte range: how many telemetry records it swallowed, from the sequence
    numbers of the telemetry records on either side (the board numbers every frame mod 256,
    so a gap of 256 or more reads short; the time span is given as well)."""
    telemetry = [(off, m) for off, m in messages if topic_of.get(m.channel_id) == TOPIC]
    updated = []
    for p in problems:
        if not p.where.startswith("bytes ") or "resumed" not in p.what:
            updated.append(p)
            continue
        lo, hi = (int(x) for x in p.where.removeprefix("bytes ").split("-"))
        before = [m for off, m in telemetry if off < lo]
        after = [m for off, m in telemetry if off >= hi]
        if before and after:
            lost = (after[0].sequence - before[-1].sequence - 1) % 256
            span = (after[0].log_time - before[-1].log_time) * 1e-9
            updated.append(Problem(p.where, f"{p.what}: {lost} telemetry records lost there (sequence numbers"
                                   f" {before[-1].sequence} to {after[0].sequence}, {span:.3f} s)", dropped=lost))
        else:
            updated.append(p)
    problems[:] = updated
