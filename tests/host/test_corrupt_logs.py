"""Logs refuse or say: a capture damaged after it was written is read as far as it can be, and
every row or record that cannot be read is counted and placed; `kappa telemetry plot` reports
them. The cases are the issue's: a CSV of 303 rows with one non-numeric cell at row 5, an MCAP
of 418 messages with 40 bytes zeroed; then truncated files."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest

from kappa.host.cli import main
from kappa.host.telemetry_log import CaptureWriter, read_capture

FIELDS = [{"name": "t_ms", "unit": "ms", "doc": "board time"}, {"name": "y", "unit": "rad", "doc": "angle"},
          {"name": "r", "unit": "rad", "doc": "reference"}, {"name": "u", "unit": "N m", "doc": "torque"},
          {"name": "kappa", "unit": "", "doc": "reduction factor"}]
META = {"param.torque_limit": "0.5", "manifest.spec_name": "lever_arm"}


def write_capture(path, n: int, events: bool = True):
    w = CaptureWriter(path, FIELDS, META)
    for i in range(n):
        if events and i == n // 3:
            w.event(i * 0.01, "param", "torque_limit", 0.25, "torque_limit = 0.25", state=1)
        w.write(i * 0.01, i % 256, {"t_ms": 10.0 * i, "y": 0.001 * i, "r": 1.0, "u": 0.1, "kappa": 1.0}, 1)
    return w.close()


def mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, end) of every record of an intact MCAP file, by its framing alone
    (opcode u8, length u64 little-endian), independently of the reader under test."""
    out, pos = [], 8
    while pos < len(data) - 8:
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((pos, opcode, pos + 9 + length))
        pos += 9 + length
    return out


def plot(path, tmp_path, capsys):
    code = main(["telemetry", "plot", str(path), "--out", str(tmp_path / "out.png")])
    return code, capsys.readouterr().err


def test_a_csv_with_one_bad_cell_loses_that_row_only_and_says_where(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("KAPPA_PROGRESS", "0")
    path = tmp_path / "cap.csv"
    write_capture(path, 303, events=False)
    lines = path.read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    row5 = header + 5                                    # line index of the 5th data row
    cells = lines[row5].split(",")
    cells[4] = "abc"                                     # the y column
    lines[row5] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    cap = read_capture(path)
    assert len(cap) == 302 and cap.dropped == 1 and len(cap.problems) == 1
    assert cap.problems[0].where == f"line {row5 + 1} (row 5)"
    assert "'abc' in column y is not a number" in cap.problems[0].what
    np.testing.assert_array_equal(cap.columns["t_ms"], [10.0 * i for i in range(303) if i != 4])  # every other row
    code, err = plot(path, tmp_path, capsys)
    assert code == 0 and (tmp_path / "out.png").stat().st_size > 10_000
    (line,) = err.strip().splitlines()
    assert "warning:" in line and "1 of 303 rows or records could not be read" in line and "(row 5)" in line


def test_an_mcap_with_40_bytes_zeroed_resumes_after_them_and_counts_what_was_lost(tmp_path, capsys, monkeypatch):
    """The zeros end one record's JSON and wipe the next one's framing: both are lost, the
    reader finds the record after them and reads on to the summary."""
    monkeypatch.setenv("KAPPA_PROGRESS", "0")
    path = tmp_path / "cap.mcap"
    write_capture(path, 418)
    data = bytearray(path.read_bytes())
    messages = [(a, e) for a, op, e in mcap_records(bytes(data)) if op == 0x05]
    start = messages[150][0] - 10
    data[start:start + 40] = bytes(40)
    path.write_bytes(bytes(data))
    cap = read_capture(path)
    # independently of the reader: the messages the zeros touch are gone, every other one is read
    hit = [m for m, (a, e) in enumerate(messages) if a < start + 40 and e > start]
    event_index = 418 // 3                             # the event was written before frame 139
    lost = [m - (m > event_index) for m in hit if m != event_index]
    expected = [10.0 * i for i in range(418) if i not in lost]
    assert len(lost) == 2
    np.testing.assert_array_equal(cap.columns["t_ms"], expected)
    assert len(cap) + cap.dropped == 418 and cap.dropped == len(lost)
    assert cap.complete and cap.summary["frames"] == 418   # the summary after the damage is read too
    where = [p.where for p in cap.problems]
    assert where == [f"byte {messages[149][0]}", f"bytes {start + 10}-{messages[151][0]}"], where
    assert "not JSON" in cap.problems[0].what and "reading resumed" in cap.problems[1].what
    assert "1 telemetry records lost there" in cap.problems[1].what
    assert [e["kind"] for e in cap.events] == ["param"]
    code, err = plot(path, tmp_path, capsys)
    assert code == 0
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "2 of 418 rows or records could not be read" in lines[0]
    assert f"bytes {start + 10}-" in lines[1]


def test_the_mcap_librarys_own_reader_stops_where_ours_resumes(tmp_path):
    """Why the reader resynchronises by hand: the mcap library's stream reader stops at the
    damaged framing (here after 150 of the 419 messages)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    path = tmp_path / "cap.mcap"
    write_capture(path, 418)
    data = bytearray(path.read_bytes())
    messages = [(a, e) for a, op, e in mcap_records(bytes(data)) if op == 0x05]
    data[messages[150][0] - 10:messages[150][0] + 30] = bytes(40)
    read = 0
    with pytest.raises(Exception):
        for record in StreamReader(io.BytesIO(bytes(data))).records:
            read += isinstance(record, Message)
    assert read == 150 and len(read_capture_bytes(tmp_path, bytes(data))) == 416


def read_capture_bytes(tmp_path, data: bytes):
    p = tmp_path / "again.mcap"
    p.write_bytes(data)
    return read_capture(p)


def test_a_record_whose_data_is_damaged_is_skipped_and_counted(tmp_path):
    path = tmp_path / "cap.mcap"
    write_capture(path, 100, events=False)
    data = bytearray(path.read_bytes())
    messages = [(a, e) for a, op, e in mcap_records(bytes(data)) if op == 0x05]
    a, e = messages[40]
    data[e - 5:e - 1] = b"\0\0\0\0"                   # inside its JSON, the framing intact
    path.write_bytes(bytes(data))
    cap = read_capture(path)
    assert len(cap) == 99 and cap.dropped == 1
    assert cap.problems[0].where == f"byte {a}" and "not JSON" in cap.problems[0].what
    assert 40 not in cap.columns["seq"]


@pytest.mark.parametrize("suffix", [".csv", ".mcap"])
def test_a_truncated_capture_says_where_it_stops(tmp_path, suffix):
    path = tmp_path / f"cap{suffix}"
    write_capture(path, 200, events=False)
    data = path.read_bytes()
    cut = len(data) * 2 // 3 + 3                       # mid-row, mid-record
    path.write_bytes(data[:cut])
    cap = read_capture(path)
    assert not cap.complete and 100 < len(cap) < 200
    assert "without the capture's summary" in cap.problems[-1].what
    np.testing.assert_array_equal(cap.columns["t_ms"], 10.0 * np.arange(len(cap)))  # all there is, in order
    if suffix == ".csv":
        assert "the file ends inside this row" in cap.problems[0].what
    else:
        assert "nothing readable after byte" in cap.problems[0].what


def test_events_are_no_corrupt_rows(tmp_path):
    path = tmp_path / "cap.csv"
    write_capture(path, 50)
    cap = read_capture(path)
    assert cap.problems == [] and len(cap) == 50
    assert cap.events == [{"t_host_s": pytest.approx(0.16), "kind": "param", "name": "torque_limit", "value": 0.25,
                           "seq": None, "state": 1}]
    assert cap.units["y"] == "rad" and cap.units["u"] == "N m" and cap.units["kappa"] == ""


def test_the_plot_takes_its_bound_from_the_capture(tmp_path):
    """torque_limit 0.5 in the capture's parameters, 0.25 after the event: the bound drawn is
    that, not the default manifest's 0.98."""
    from kappa.host.telemetry_plot import limit_in_force

    path = tmp_path / "cap.mcap"
    write_capture(path, 90)
    times, values = limit_in_force(read_capture(path))
    assert list(values) == [0.5, 0.25, 0.25]
    assert times[1] == pytest.approx(0.30, abs=1e-9)   # at the frame after the event (t_ms 300)
