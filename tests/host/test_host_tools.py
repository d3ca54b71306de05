"""`kappa param` and `kappa telemetry` end to end against the real firmware on the emulated board."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from support import REPO
from kappa.codegen.generate import generate
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.specs import load_spec
from kappa.host.board import Board
from kappa.host.telemetry_capture import OverrunCount, capture
from kappa.host.telemetry_log import read_capture
from support.firmware import build_default, manifest_of, open_board

pytestmark = pytest.mark.avr

FRAMES_10S = 1000  # 10 s of board time at 100 Hz (decimation 5 of the 500 Hz loop)


def kappa(*args, check=False):
    out = subprocess.run([sys.executable, "-m", "kappa.host.cli", *args], capture_output=True, text=True)
    if check:
        assert out.returncode == 0, out.stderr
    return out


@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.mark.parametrize("url", ["sim", "can:sim"])  # UART on simavr; CAN: the firmware core on a virtual bus
def test_param_round_trip_through_the_cli(tmp_path, fw, url):
    port = ["--port", url, "--eeprom", str(tmp_path / "eeprom.bin")]
    listed = json.loads(kappa("param", "list", "--json", *port, check=True).stdout)["parameters"]
    manifest = {p["name"]: p for p in manifest_of(fw)["parameters"]}
    for row in listed:
        if row["name"] in manifest:  # names, bounds and defaults are the manifest's
            m = manifest[row["name"]]
            assert (row["min"], row["max"], row["default"]) == pytest.approx((m["min"], m["max"], m["default"]))
    out = json.loads(kappa("param", "set", "prediction_time", "0.3", "--save", "--json", *port, check=True).stdout)
    assert out["applied"] == pytest.approx(0.3, rel=1e-7)  # float32 on the board
    # a fresh boot of the emulated board loads the saved value from the EEPROM image
    assert json.loads(kappa("param", "get", "prediction_time", "--json", *port, check=True).stdout)["value"] == \
        pytest.approx(0.3, rel=1e-7)
    kappa("param", "reset", "--save", *port, check=True)
    assert json.loads(kappa("param", "get", "prediction_time", "--json", *port, check=True).stdout)["value"] == \
        pytest.approx(0.2, rel=1e-7)


def test_out_of_range_is_refused_and_the_old_value_kept(tmp_path, fw):
    port = ["--port", "sim", "--eeprom", str(tmp_path / "eeprom.bin")]
    out = kappa("param", "set", "observer_eps", "7", *port)
    assert out.returncode == 2
    assert out.stderr.strip() == ("kappa param: error: observer_eps = 7.0 refused: out_of_range "
                                  "(the board keeps 0.02); allowed [0.005, 0.5] s")


@pytest.mark.parametrize("args, message", [
    (["param", "get", "prediction_time", "--port", "/dev/ttyKAPPA0"], "no serial port /dev/ttyKAPPA0"),
    (["param", "get", "nope", "--port", "sim"], "no parameter 'nope'; known: prediction_time"),
    (["param", "get", "--port", "sim"], "needs a parameter name"),
    (["telemetry", "plot", "/nonexistent/cap.mcap"], "no such capture file"),
    (["telemetry", "capture", "--port", "/dev/ttyKAPPA0", "--out", "x.txt"], "must end in .csv or .mcap"),
    (["param", "list", "--port", "sim", "--manifest", "/nonexistent.json"], "cannot read the manifest"),
    (["param", "list", "--port", "/dev/ttyKAPPA0", "--numeric", "fixed"], "it takes --port sim"),
    (["param", "list", "--port", "/dev/ttyKAPPA0", "--plant"], "it takes --port sim"),
    (["param", "list", "--port", "/dev/ttyKAPPA0", "--spec", "damped_pendulum"], "it takes --port sim"),
    (["param", "list", "--port", "sim", "--plant-scale", "r1=1.2"], "add --plant"),
    (["param", "list", "--port", "sim", "--plant", "--plant-scale", "r1"], "NAME=FACTOR"),
    (["param", "list", "--port", "sim", "--spec", "damped_pendulum", "--plant", "--manifest",
      str(REPO / "firmware/generated/kappa_manifest.json")], "not the one the manifest was generated from ('lever_arm'"),
])
def test_bad_input_is_one_line_and_nonzero(tmp_path, fw, args, message):
    out = kappa(*args)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and message in out.stderr, out.stderr


def test_the_emulated_board_runs_the_fixed_point_firmware_on_request(tmp_path, fw):
    """--numeric fixed with --port sim: the capture's metadata (from HELLO) names the arithmetic."""
    out_file = tmp_path / "cap.csv"
    kappa("telemetry", "capture", "--port", "sim", "--numeric", "fixed", "--eeprom", str(tmp_path / "e.bin"),
          "--duration", "1", "--out", str(out_file), check=True)
    assert read_capture(out_file).metadata["board.numeric"] == "fixed"
    kappa("telemetry", "capture", "--port", "sim", "--eeprom", str(tmp_path / "e.bin"),
          "--duration", "1", "--out", str(out_file), check=True)
    assert read_capture(out_file).metadata["board.numeric"] == "float"


@pytest.mark.parametrize("plant_args", [(), ("--plant-scale", "r1=1.2", "--plant-scale", "r2=1.2",
                                               "--plant-disturbance", "0.3", "0.5")], ids=["nominal", "figs10-13"])
def test_the_emulated_board_with_plant_moves_the_arm_as_the_simulation_does(tmp_path, fw, plant_args):
    """--port sim --plant: the firmware drives the lever arm through its pins, reads it back
    through the encoder and the MPU-6050, and the default step (0 -> 1 rad) comes out as the
    Python simulation of the same law, plant and encoder has it, for the nominal plant and for
    the one of figs. 10-13 (arms 20 % longer, d = 0.3 sin(0.5 t)); without --plant nothing moves."""
    from kappa.sim.disturbances import NoDisturbance, Sinusoid
    from kappa.sim.kappa_controller import KappaController
    from kappa.sim.plant import PlantModel, arm_length_error
    from kappa.sim.references import make_reference
    from kappa.sim.sensors import Encoder, SensorSuite
    from kappa.sim.simulate import simulate

    port = ["--port", "sim", "--eeprom", str(tmp_path / "e.bin")]
    kappa("param", "set", "gyro_enable", "1", "--save", *port, check=True)
    bare, moved = tmp_path / "bare.csv", tmp_path / "moved.csv"
    kappa("telemetry", "capture", *port, "--arm", "--duration", "0.5", "--no-live", "--out", str(bare), check=True)
    # 4 s of wall time for the 2 s the step needs: a realtime emulated board on a busy machine runs slow
    kappa("telemetry", "capture", *port, "--plant", *plant_args, "--arm", "--duration", "4", "--no-live",
          "--out", str(moved), check=True)
    b = read_capture(bare).columns
    assert np.all(b["y"] == 0.0) and np.all(b["gyro"] == 0.0)  # no motor, no sensor on the pins
    assert np.max(b["u"]) == pytest.approx(0.98)              # the law saturates against a dead arm

    spec = load_spec()
    count = 2 * np.pi / 2400  # the protocol's default encoder: 600 lines, x4
    perturbed = bool(plant_args)
    ref = simulate(KappaController(spec), PlantModel(spec, arm_length_error(spec, 0.2) if perturbed else None),
                   make_reference("step"), 2.0, SensorSuite(Encoder(count)),
                   Sinusoid() if perturbed else NoDisturbance())
    c = read_capture(moved).columns
    y, r = c["y"], c["r"]
    np.testing.assert_allclose(y / count, np.round(y / count), atol=1e-3)  # on the encoder's grid
    last = np.flatnonzero(c["state"].astype(int) & 1)[-1]                  # the last frame before the disarm
    assert abs(y[last] - r[last]) <= 2 * count                              # settled on 1 rad
    # the overshoot: both quantised by the same encoder, the board's torque through 16-bit PWM
    # duty and the DC-motor model (measured 0.3 count apart)
    assert abs(y.max() - ref.x1.max()) <= 2 * count
    # the arm's peak rate as the MPU-6050 reports it (LSB 1/131 deg/s, sampled by 100 Hz
    # telemetry) against the simulated plant's (measured 0.9 % apart)
    assert c["gyro"].max() == pytest.approx(ref.x2.max(), rel=0.03)
    # time from the first drive to 0.5 rad: within one telemetry period and one sample
    armed = c["t_ms"][np.argmax(c["u"] != 0)]
    t_half = (c["t_ms"][np.argmax(y > 0.5)] - armed) / 1000
    assert t_half == pytest.approx(ref.t[np.argmax(ref.x1 > 0.5)], abs=0.012)


def test_plant_options_build_the_plant_they_name():
    from kappa.host.cli import build_parser
    from kappa.host.commands.emulated import pin_plant_for

    args = build_parser().parse_args(["param", "list", "--port", "sim", "--plant", "--plant-scale", "r1=1.2",
                                      "--plant-scale", "r2=1.2", "--plant-disturbance", "0.3", "0.5"])
    with pin_plant_for(args.spec, manifest_of(build_default()), args) as plant:
        assert plant.plant.physical_scale == {"r1": 1.2, "r2": 1.2}
        assert plant.disturbance.describe() == "d = 0.3 sin(0.5 t) rad/s^2"
        assert plant.gyro and not plant.record


def test_a_capture_that_faults_the_board_says_so(tmp_path, fw):
    """encoder_invert set wrongly, armed with the plant on the pins: the arm runs away, the
    firmware's range failsafe disarms it, and the capture says which fault and when (exit 3)."""
    port = ["--port", "sim", "--eeprom", str(tmp_path / "e.bin")]
    kappa("param", "set", "encoder_invert", "1", "--save", *port, check=True)
    out_file = tmp_path / "runaway.csv"
    out = kappa("telemetry", "capture", *port, "--plant", "--arm", "--duration", "2", "--no-live", "--json",
                "--out", str(out_file))
    assert out.returncode == 3, out.stderr
    summary = json.loads(out.stdout)
    name, t_ms = summary["faults"].removesuffix("ms").split("@")
    assert name == "fault_range" and summary["fault_list"] == [{"fault": "fault_range", "t_ms": int(t_ms)}]
    assert summary["reboots"] == 0 and summary["reboot_list"] == []
    assert "the board raised fault_range at t = " in out.stderr and "position range" in out.stderr
    cap = read_capture(out_file).columns
    # the first record past the fault's time is disarmed: torque 0; the one before still drove
    after = cap["t_ms"] >= int(t_ms)
    assert np.all(cap["u"][after] == 0.0) and cap["u"][~after][-1] != 0.0
    assert np.abs(cap["y"][after][0]) > np.pi  # measured beyond the range when it tripped
    from kappa.host.telemetry_plot import capture_events, plot_capture

    [(t_event, what)] = capture_events(out_file)   # seconds from the first record; ms / 1000 in both: 1e-9 s
    assert what == "fault_range" and t_event == pytest.approx((int(t_ms) - cap["t_ms"][0]) / 1000, abs=1e-9)
    assert plot_capture(out_file, tmp_path / "runaway.png", 0.98).stat().st_size > 0  # marked on the plot


@pytest.mark.parametrize("sample_time_s", [0.002, 0.001])
def test_a_capture_counts_the_periods_the_board_missed(tmp_path, fw, sample_time_s):
    """DEBUG stall makes one period's work 5 ms longer (interrupts on) on the real firmware: the
    timer ticks that fall inside it are missed. The tick's own work besides the stall is more
    than 0 and under 0.1 ms, so the stalled tick ends between 5 and 5.1 ms after it began and
    floor(5 ms / Ts) ticks fall inside (2 at 2 ms, 5 at 1 ms). The capture counts them from the telemetry, the board's counters agree,
    the stalled period's work reads as 'longer than a period' (65535), and the plot marks it."""
    from kappa.codegen.protocol import DEBUG_STALL_MS
    from kappa.host.telemetry_plot import capture_events

    expected = int(DEBUG_STALL_MS * 1e-3 // sample_time_s)
    path = tmp_path / "stall.csv"
    with open_board(fw, realtime=True) as board:
        board.check()
        board.param_set("sample_time", sample_time_s)
        board.param_set("telemetry_decimation", round(0.01 / sample_time_s))   # 100 Hz at 115200 baud
        before = board.counters()
        stalled: list[float] = []
        start = time.monotonic()

        def until() -> bool:
            if not stalled and time.monotonic() - start > 0.3:
                stalled.append(time.monotonic())
                board.debug("stall")
            return time.monotonic() - start > 0.8

        summary = capture(board, path, None, {}, until=until)
        after = board.counters()
    assert before["overruns"] == 0 and before["period_cycles_max"] < 0.1 * sample_time_s * 16e6
    assert after["overruns"] == expected and summary["overruns"] == expected
    assert after["period_cycles_max"] == 0xFFFF
    assert summary["faults"] == "none" and summary["lost_frames"] == 0 and summary["reboots"] == 0
    column = read_capture(path).columns["overruns"]
    assert column[0] == 0 and column[-1] == expected and np.count_nonzero(np.diff(column)) == 1
    assert [label for _, label in capture_events(path)] == ["DEBUG stall", f"overruns ({expected})"]  # in order
    assert f"missed {expected} control periods" in OverrunCount.warning(summary)
    assert OverrunCount.warning({**summary, "overruns": 0}) is None


def test_the_emulated_board_runs_another_spec_with_its_plant(tmp_path, fw):
    """--port sim --spec NAME: firmware built for that spec, its manifest, its plant on the pins."""
    out_file = tmp_path / "pendulum.csv"
    kappa("telemetry", "capture", "--port", "sim", "--spec", "damped_pendulum", "--plant", "--arm",
          "--eeprom", str(tmp_path / "e.bin"), "--duration", "4", "--no-live", "--out", str(out_file), check=True)
    cap = read_capture(out_file)
    assert cap.metadata["board.spec_name"] == "damped_pendulum"
    assert cap.metadata["manifest.spec_hash"] == load_spec("damped_pendulum").hash
    y, r = cap.columns["y"], cap.columns["r"]
    last = np.flatnonzero(cap.columns["state"].astype(int) & 1)[-1]         # the last frame before the disarm
    assert y[0] == 0.0 and r[last] == 1.0
    assert abs(y[last] - r[last]) <= 3 * 2 * np.pi / 2400  # the step settled, to 3 encoder counts


def test_a_board_for_another_spec_is_refused_naming_it(tmp_path, fw):
    generate(load_spec("damped_pendulum"), ControllerOptions(), tmp_path)
    out_file = tmp_path / "cap.csv"
    out = kappa("telemetry", "capture", "--port", "sim", "--manifest", str(tmp_path / "kappa_manifest.json"),
                "--duration", "1", "--out", str(out_file))
    assert out.returncode == 1  # a runtime failure: the board is not the manifest's
    assert "the board runs spec 'lever_arm'" in out.stderr and "not 'damped_pendulum'" in out.stderr
    hint = out.stderr.strip().split("to talk to the board as it is, --manifest ")[1]  # the board's own
    assert Path(hint).resolve() == REPO / "firmware/generated/kappa_manifest.json"
    assert not out_file.exists()  # nothing half-written


@pytest.mark.parametrize("suffix, url", [(".csv", "sim"), (".mcap", "sim"), (".mcap", "can:sim")])
def test_ten_seconds_at_100_hz_lose_no_frame(tmp_path, fw, suffix, url):
    path = tmp_path / f"cap{suffix}"
    board = open_board(fw) if url == "sim" else Board.open(url, manifest_of(fw))
    with board:
        board.check()
        seen = []
        board.frame_listeners.append(lambda f: seen.append(f.name))
        summary = capture(board, path, None, {"test": "1"}, arm=False,
                          until=lambda: seen.count("telemetry") >= FRAMES_10S + 1)
    cap = read_capture(path)
    assert summary["gaps"] == 0 and summary["lost_frames"] == 0
    assert len(cap) >= FRAMES_10S + 1
    t_ms = cap.columns["t_ms"]
    assert t_ms[FRAMES_10S] - t_ms[0] == 10_000  # exactly 10 s of board time, every 10 ms frame present
    np.testing.assert_array_equal(np.diff(t_ms), 10)


class CorruptingLink:
    """Flips one byte inside every `every`-th frame coming from the board (never a 0x00)."""

    def __init__(self, serial, every: int = 23) -> None:
        object.__setattr__(self, "_serial", serial)
        object.__setattr__(self, "every", every)
        object.__setattr__(self, "frame", -1)  # -1: not yet at a frame boundary
        object.__setattr__(self, "pos", 0)
        object.__setattr__(self, "corrupted", 0)

    def __getattr__(self, name):
        return getattr(self._serial, name)

    def __setattr__(self, name, value):
        setattr(self._serial, name, value)

    def read(self, n=1):
        data = bytearray(self._serial.read(n))
        for i, byte in enumerate(data):
            if byte == 0:
                object.__setattr__(self, "frame", self.frame + 1 if self.frame >= 0 else 0)
                object.__setattr__(self, "pos", 0)
                continue
            object.__setattr__(self, "pos", self.pos + 1)
            if self.frame > 0 and self.frame % self.every == 0 and self.pos == 3:
                data[i] = byte ^ 0x55 if byte ^ 0x55 else byte ^ 0xAA
                object.__setattr__(self, "corrupted", self.corrupted + 1)
        return bytes(data)


def test_corruption_on_the_link_is_detected_and_counted_exactly(tmp_path, fw):
    """Every corrupted frame is dropped and counted, and nothing else is lost. The board runs in
    real time: free-running, it streams many times faster than the link's 115200 baud, and a
    host stalled by a loaded machine then overflows the emulator's buffer (a real loss, but not
    the one this test counts)."""
    path = tmp_path / "cap.mcap"
    with open_board(fw, realtime=True) as board:
        board.check()
        link = CorruptingLink(board.serial)
        board.serial = link
        bad_before = board.decoder.bad_frames
        count, bad_at_telemetry = [], [bad_before]

        def seen(frame) -> None:
            count.append(1)
            if frame.name == "telemetry":
                bad_at_telemetry[0] = board.decoder.bad_frames

        board.frame_listeners.append(seen)
        # stop once every corrupted frame so far was decoded and a good telemetry frame followed
        # it: a lost frame is counted when the next one shows the gap in the sequence numbers
        summary = capture(board, path, None, {},
                          until=lambda: len(count) >= 600 and bad_at_telemetry[0] - bad_before == link.corrupted)
        dropped = board.decoder.bad_frames - bad_before
    assert link.corrupted >= 20
    assert summary["lost_frames"] == link.corrupted == dropped
    assert summary["gaps"] == link.corrupted  # never two neighbours: one gap each
    cap = read_capture(path)
    assert cap.summary["lost_frames"] == link.corrupted


def test_kappa_serve_keeps_one_board_between_commands(tmp_path, fw):
    """kappa serve: one emulated board on a TCP port, reached with --port socket://...: a value
    set without --save is still there for the next command, the board's clock runs on, the plant
    moves; a second client meanwhile is turned away in one line; Ctrl-C and SIGTERM stop it (exit
    0), and a fresh board has the saved values only."""
    import signal

    eeprom = tmp_path / "e.bin"

    def serve():
        # started with SIGINT ignored, as pytest-xdist's and nohup's children are: Ctrl-C must stop it all the same
        proc = subprocess.Popen([sys.executable, "-m", "kappa.host.cli", "serve", "--tcp", "0", "--plant",
                                 "--eeprom", str(eeprom), "--duration", "60"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
        line = proc.stdout.readline()
        assert "socket://127.0.0.1:" in line, line + proc.stderr.read()
        return proc, line.split(" is on ")[1].split(";")[0]

    proc, url = serve()
    try:
        kappa("param", "set", "observer_eps", "0.03", "--save", "--port", url, check=True)  # saved (the table)
        kappa("param", "set", "prediction_time", "0.3", "--port", url, check=True)        # then, not saved
        got = json.loads(kappa("param", "get", "prediction_time", "--json", "--port", url, check=True).stdout)
        assert got["value"] == pytest.approx(0.3, rel=1e-7)   # the same board: the value is kept
        out_file = tmp_path / "served.csv"
        kappa("telemetry", "capture", "--arm", "--duration", "1.5", "--no-live", "--out", str(out_file),
              "--port", url, check=True)
        cap = read_capture(out_file).columns
        assert cap["t_ms"][0] > 0                             # its clock ran on since boot
        assert abs(cap["y"][-1] - cap["r"][-1]) < 0.02        # the plant took the step
        import serial

        holder = serial.serial_for_url(url, timeout=0.5)      # another client holds the board
        busy = kappa("param", "get", "prediction_time", "--port", url)
        holder.close()
        assert busy.returncode == 1 and len(busy.stderr.strip().splitlines()) == 1  # a runtime failure
        assert "was lost" in busy.stderr and "one client at a time" in busy.stderr
        taken = kappa("serve", "--tcp", url.rsplit(":", 1)[1], "--eeprom", str(tmp_path / "e2.bin"), "--duration", "1")
        assert taken.returncode == 1 and "Address already in use" in taken.stderr  # a second server: one line
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "kappa serve: stopped" in out

    proc, url = serve()                                        # a fresh board, the same EEPROM file
    try:
        values = {p["name"]: p["value"] for p in
                  json.loads(kappa("param", "list", "--json", "--port", url, check=True).stdout)["parameters"]}
    finally:
        proc.send_signal(signal.SIGTERM)                     # as a service manager stops it
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0 and "kappa serve: stopped" in out
    assert values["observer_eps"] == pytest.approx(0.03, rel=1e-7) and values["prediction_time"] == pytest.approx(0.2)


def test_the_live_view_runs_beside_the_capture(tmp_path, fw):
    """--live: the rich table refreshes while frames are written (the view is only drawn, so the
    check is that the capture beneath it is complete)."""
    path = tmp_path / "live.csv"
    with open_board(fw) as board:
        board.check()
        summary = capture(board, path, 1.0, {}, live=True)
    assert summary["frames"] >= 50 and summary["lost_frames"] == 0 and summary["faults"] == "none"
    assert len(read_capture(path)) == summary["frames"]
