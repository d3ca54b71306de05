"""Capture files: round trip, gap counting, killed writers leave readable files."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from kappa.host.telemetry_log import CaptureFileError, CaptureWriter, GapCounter, read_capture

FIELDS = ["y", "r", "u", "kappa"]
META = {"spec_hash": "4fd4778f", "firmware": "0.1.0", "param.prediction_time": "0.2"}


def frames(n, skip=()):
    seq = 0
    for i in range(n):
        if i in skip:
            seq = (seq + 1) % 256
            continue
        yield i * 0.01, seq, {"y": 0.001 * i, "r": 1.0, "u": -0.5 + i * 1e-3, "kappa": 1.0}
        seq = (seq + 1) % 256


def test_gap_counter_wraps_and_counts_exactly():
    g = GapCounter(256)
    for s in [250, 251, 253, 254, 255, 0, 1, 5]:
        g.feed(s)
    assert (g.gaps, g.lost) == (2, 4)  # 252 missing; 2, 3, 4 missing


@pytest.mark.parametrize("suffix", [".csv", ".mcap"])
def test_round_trip_with_metadata_and_gaps(tmp_path, suffix):
    path = tmp_path / f"cap{suffix}"
    w = CaptureWriter(path, FIELDS, META)
    for f in frames(600, skip={100, 300, 301}):  # crosses the 8-bit sequence wrap twice
        w.write(*f)
    summary = w.close({"faults": "fault_range@1234ms"})
    assert (summary["gaps"], summary["lost_frames"], summary["frames"]) == (2, 3, 597)
    cap = read_capture(path)
    assert {k: cap.metadata[k] for k in META} == META
    assert cap.metadata["capture.format"] == "2" and int(cap.metadata["capture.start_epoch_ns"]) > 0
    assert cap.summary == summary  # the extra entries too, numbers as numbers, in both formats
    assert cap.problems == [] and cap.complete
    assert cap.fields == FIELDS and len(cap) == 597
    expected = [f for f in frames(600, skip={100, 300, 301})]
    np.testing.assert_array_equal(cap.columns["u"], [f[2]["u"] for f in expected])
    np.testing.assert_array_equal(cap.columns["seq"], [f[1] for f in expected])


def test_mcap_opens_with_the_mcap_reader(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "cap.mcap"
    w = CaptureWriter(path, FIELDS, META)
    for f in frames(50):
        w.write(*f)
    w.close()
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary().statistics.message_count == 50
        messages = list(reader.iter_messages(topics=["/kappa/telemetry"]))
        assert len(messages) == 50 and messages[3][2].sequence == 3
        assert {m.name for m in reader.iter_metadata()} == {"kappa", "capture_summary"}


@pytest.mark.parametrize("suffix", [".csv", ".mcap"])
def test_a_killed_capture_is_still_readable(tmp_path, suffix):
    path = tmp_path / f"killed{suffix}"
    script = textwrap.dedent(f"""
        import time
        from kappa.host.telemetry_log import CaptureWriter
        w = CaptureWriter({str(path)!r}, {FIELDS!r}, {META!r})
        i = 0
        while True:
            w.write(i * 0.01, i % 256, {{"y": i, "r": 1.0, "u": 0.5, "kappa": 1.0}})
            i += 1
            if i == 200:
                print("ready", flush=True)
            time.sleep(0.0005)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not path.exists()               # never renamed: no file passes for a finished capture
    (partial,) = tmp_path.glob(f".killed.kappa-tmp-*{suffix}")
    cap = read_capture(partial)            # the temporary file holds everything up to the kill
    assert len(cap) >= 200
    np.testing.assert_array_equal(cap.columns["y"], np.arange(len(cap)))
    assert {k: cap.metadata[k] for k in META} == META
    assert not cap.complete and "without the capture's summary" in cap.problems[-1].what


def test_bad_paths_are_one_clear_error(tmp_path):
    with pytest.raises(CaptureFileError, match="must end in .csv or .mcap"):
        CaptureWriter(tmp_path / "x.txt", FIELDS, META)
    with pytest.raises(CaptureFileError, match="no such capture file"):
        read_capture(tmp_path / "missing.csv")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(CaptureFileError, match="junk.mcap"):
        read_capture(junk)
