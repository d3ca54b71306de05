"""A capture sees everything the board does: a board made to hang reboots by its watchdog
during `kappa telemetry capture`, and the capture names the reboot, exits 3, and records the
state bits of every frame and the events (arm, the parameter change made during it, the DEBUG
hang, the reboot, the parameters read back after it) in time order, in CSV and in MCAP. The
MCAP is read back with the mcap library: epoch timestamps, an events channel, units in the
schema. Real firmware on the emulated board; nothing on the firmware side is faked."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from kappa.codegen import protocol
from kappa.host.telemetry_log import read_capture
from support.firmware import build_default, manifest_of

pytestmark = pytest.mark.avr

ARMED = protocol.STATE.value("armed")
WATCHDOG = protocol.STATE.value("watchdog_reset")
SET_AT_S, HANG_AT_S, DURATION_S = 0.6, 1.4, 3.0


def kappa(*args):
    return subprocess.run([sys.executable, "-m", "kappa.host.cli", *args], capture_output=True, text=True,
                          env={**__import__("os").environ, "KAPPA_PROGRESS": "0"})


@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.fixture(scope="module", params=[".csv", ".mcap"])
def hung(request, fw, tmp_path_factory):
    """One capture through a hang per format: (path, the process, wall clock before and after [ns])."""
    tmp = tmp_path_factory.mktemp("hang")
    path = tmp / f"hang{request.param}"
    before = time.time_ns()
    out = kappa("telemetry", "capture", "--port", "sim", "--eeprom", str(tmp / "e.bin"), "--arm",
                "--duration", str(DURATION_S), "--set", f"torque_limit=0.5@{SET_AT_S}", "--inject", f"hang@{HANG_AT_S}",
                "--json", "--no-live", "--out", str(path))
    return path, out, before, time.time_ns()


def test_the_capture_names_the_reboot_and_exits_3(hung):
    path, out, _, _ = hung
    assert out.returncode == 3, out.stderr
    summary = json.loads(out.stdout)
    assert summary["reboots"] == 1 and len(summary["reboot_list"]) == 1
    reboot = summary["reboot_list"][0]
    assert reboot["reset_cause"] == "watchdog" and "boot HELLO" in reboot["why"]
    assert HANG_AT_S < reboot["t_host_s"] < DURATION_S
    assert summary["fault_list"] == [] and isinstance(summary["frames"], int) and summary["frames"] > 100
    lines = [ln for ln in out.stderr.splitlines() if "rebooted" in ln]
    assert len(lines) == 1 and "reset cause watchdog" in lines[0] and "disarmed" in lines[0]
    assert path.exists() and not list(path.parent.glob(".*kappa-tmp*"))


def test_the_file_has_the_state_of_every_frame_and_the_events_in_order(hung, fw):
    path, _, _, _ = hung
    cap = read_capture(path)
    assert cap.problems == [] and cap.complete
    state = cap.columns["state"].astype(int)
    t_ms, host = cap.columns["t_ms"], cap.columns["t_host_s"]
    boot = int(np.flatnonzero(np.diff(t_ms) < 0)[0]) + 1       # the board's clock starts again
    armed_at, hang_at = cap.events[0]["t_host_s"], cap.events[2]["t_host_s"]
    between = (host > armed_at) & (host < hang_at)
    assert between.sum() > 30 and np.all(state[between] & ARMED)   # armed from the ARM to the hang
    assert not np.any(state[boot:] & ARMED)                    # the reset board is disarmed ...
    assert np.all(state[boot:] & WATCHDOG)                     # ... and says why
    assert t_ms[boot] < 500 < t_ms[boot - 1]
    cap.events = [e for e in cap.events if e["kind"] != "retry"]   # a slow machine may need one
    kinds = [(e["kind"], e["name"]) for e in cap.events]
    assert kinds == [("arm", "host"), ("param", "torque_limit"), ("debug", "hang"), ("reboot", "watchdog"),
                     ("param", "torque_limit"), ("disarm", "host")], kinds
    values = [e["value"] for e in cap.events if e["kind"] == "param"]
    default = next(p["default"] for p in manifest_of(fw)["parameters"] if p["name"] == "torque_limit")
    assert values[0] == 0.5 and values[1] == pytest.approx(default, rel=1e-7)  # the EEPROM had nothing saved
    times = [e["t_host_s"] for e in cap.events]
    assert times == sorted(times)
    reboot_t = cap.events[3]["t_host_s"]
    host = cap.columns["t_host_s"]
    assert host[boot - 1] < reboot_t <= host[boot]             # between the last frame before and the first after
    assert cap.summary["reboots"] == 1 and cap.summary["events"] == 6 + cap.summary["retries"]


def test_the_plot_draws_the_limit_in_force_from_the_capture(hung, tmp_path):
    """`kappa telemetry plot` takes the bound from the capture: 0.98, 0.5 from the set, the
    default again after the reboot, whatever the manifest says."""
    from kappa.host.telemetry_plot import capture_events, limit_in_force

    path, _, _, _ = hung
    cap = read_capture(path)
    times, values = limit_in_force(cap)
    np.testing.assert_allclose(values[:-1], [0.98, 0.5, 0.98], rtol=1e-7)
    assert times[0] < times[1] < times[2] < times[3]
    labels = [label for _, label in capture_events(cap)]
    assert labels[:3] == ["torque_limit = 0.5", "DEBUG hang", "reboot (watchdog)"]
    out = kappa("telemetry", "plot", str(path), "--out", str(tmp_path / "hang.png"))
    assert out.returncode == 0 and out.stderr == "", out.stderr
    assert (tmp_path / "hang.png").stat().st_size > 10_000


def test_the_mcap_reads_back_with_the_mcap_library(hung):
    """Epoch log and publish times (inside the wall-clock span of the command), an events
    channel holding the parameter change made during the capture, units and descriptions in
    the telemetry schema."""
    path, _, before, after = hung
    if path.suffix != ".mcap":
        pytest.skip("the MCAP half")
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        messages = list(reader.iter_messages())
    topics = {ch.topic for ch in summary.channels.values()}
    assert topics == {"/kappa/telemetry", "/kappa/events"}
    props = schemas["kappa.Telemetry"]["properties"]
    assert (props["y"]["unit"], props["u"]["unit"], props["t_ms"]["unit"]) == ("rad", "N m", "ms")
    assert props["y"]["description"] == "measured position" and "armed 0x01" in props["state"]["description"]
    stamps = [m.log_time for _, _, m in messages]
    assert all(before <= m.log_time == m.publish_time <= after for _, _, m in messages)
    assert stamps == sorted(stamps)
    events = [json.loads(m.data) for _, ch, m in messages if ch.topic == "/kappa/events"]
    change = [e for e in events if e["kind"] == "param" and e["value"] == 0.5]
    assert len(change) == 1 and change[0]["name"] == "torque_limit"
    assert {"kind", "name", "value", "text", "seq", "state", "t_ms"} == set(schemas["kappa.Event"]["properties"])
    telemetry = [json.loads(m.data) for _, ch, m in messages if ch.topic == "/kappa/telemetry"]
    assert all(isinstance(t["state"], int) for t in telemetry)


def test_the_csv_header_carries_units(hung):
    path, _, _, _ = hung
    if path.suffix != ".csv":
        pytest.skip("the CSV half")
    header = next(line for line in path.read_text().splitlines() if not line.startswith("#"))
    columns = header.split(",")
    assert columns[:4] == ["t_host_s [s]", "seq", "state", "t_ms [ms]"]
    assert "y [rad]" in columns and "u [N m]" in columns and columns[-3:] == ["event", "event_name", "event_value"]
