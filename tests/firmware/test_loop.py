"""The control loop of the real firmware at 500 Hz on the emulated board in real time:
no overrun with telemetry at 100 Hz over 115200 baud, telemetry laid out as the manifest says,
cycles per step exact (simavr markers) and equal to the bench's figure; build limits."""

from __future__ import annotations

import collections
import time

import numpy as np
import pytest

from kappa.codegen.specs import load_spec
from kappa.host import bench_avr, firmware
from support.firmware import build_default, open_board

pytestmark = pytest.mark.avr

MARK_STEP_BEGIN, MARK_STEP_END = 2, 3
#: The firmware's timed interval also holds the argument loads and result moves around the call
#: and its interrupt-lock instructions, which the bench's empty-interval calibration removes: the
#: firmware's figure is the bench's plus this many cycles (measured 6), the same for every sample.
CALL_SITE_CYCLES_MAX = 8


@pytest.fixture(scope="module")
def fw():
    return build_default()


def test_flash_and_static_ram_within_budget(fw):
    assert fw.flash_bytes <= 17 * 1024, fw.flash_bytes   # of 32256; the motor stage (#30) took it past 16 KB
    assert fw.sram_bytes <= 1024, fw.sram_bytes
    assert firmware.sizes(fw.elf) == (fw.flash_bytes, fw.sram_bytes)


def test_no_overrun_at_500_hz_with_telemetry_at_100_hz(fw):
    with open_board(fw, realtime=True) as b:
        emulated = b.transport.board
        assert b.param_get("sample_time") == pytest.approx(0.002)
        assert b.param_get("telemetry_decimation") == 5
        b.param_set("reference_mode", 2)                   # periodic path: varied step costs
        b.discard()
        b.arm()
        rows = b.telemetry(duration_s=1.5, keepalive=True)
        b.disarm()
        counters = b.counters()
        markers = emulated.markers()
    armed = [r for r in rows if r["state"] & 1]
    assert len(armed) >= 120                                # 100 Hz for ~1.5 s
    t = np.array([r["t_ms"] for r in rows])
    assert set(np.diff(t)) == {10}                          # every record, 10 ms apart
    assert counters["overruns"] == 0 and all(r["overruns"] == 0 for r in rows)
    assert counters["tx_dropped"] == 0 and counters["uart_errors"] == 0
    assert b.decoder.bad_frames == 0 and b.decoder.counters["seq_gaps"] == 0
    # the firmware's own count of each step is simavr's exact count between the step markers
    steps = set(bench_avr.marker_intervals(markers, MARK_STEP_BEGIN, MARK_STEP_END))
    assert all(r["step_cycles"] in steps for r in armed)
    assert max(r["step_cycles"] for r in armed) < 0.25 * 32000    # well inside the 2 ms period


def test_cycles_per_step_equal_the_bench_figure(fw):
    spec = load_spec()
    bench = bench_avr.bench(spec)
    inputs = bench_avr.recorded_inputs(spec)
    with open_board(fw) as b:
        b.param_set("telemetry_decimation", 0)
        cycles, results = [], []
        for i, row in enumerate(inputs):
            r = b.pil_step(*(float(x) for x in row), reset=i == 0)
            cycles.append(r["cycles"])
            results.append([r["u"], r["u_unc"]])
    offsets = collections.Counter(np.array(cycles) - np.array(bench.step_cycles))
    (offset,) = offsets                                     # sample by sample: one constant
    assert 0 <= offset <= CALL_SITE_CYCLES_MAX, offsets
    print(f"firmware cycles per step = bench + {offset} for all {len(inputs)} samples")
    np.testing.assert_array_equal(np.array(results, dtype=np.float32), bench.results[:, :2])


def test_telemetry_record_is_the_manifest_layout(fw):
    from kappa.host.board import TelemetryLayout

    with open_board(fw) as b:
        layout = TelemetryLayout(b.manifest["telemetry"])
        assert b.hello().telemetry_count == len(layout.names)
        deadline = time.monotonic() + 10
        while not b.telemetry_frames and time.monotonic() < deadline:
            b.pump(0.05)
        frame = b.telemetry_frames.popleft()
    assert len(frame["record"]) == layout.size
    row = layout.decode(frame["record"])
    assert row["kappa"] == 1.0 and row["u"] == 0.0 and row["t_ms"] % 10 == 0
