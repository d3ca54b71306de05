"""Each sign of a reboot the capture watches for, one at a time, on frames built here (the
whole path through the real firmware is tests/host/test_capture_events.py): a boot HELLO, the
board's clock going back, COUNTERS' uptime going back, the watchdog bit appearing, the armed bit
lost without a fault. One reboot is one event, whatever signs it shows; a fault or a disarm the
host asked for is none."""

from __future__ import annotations

import pytest

from kappa.codegen import protocol
from kappa.host.board import BoardEvent
from kappa.host.protocol import Frame
from kappa.host.telemetry_capture import BoardWatch
from kappa.host.telemetry_log import CaptureWriter, read_capture

ARMED = protocol.STATE.value("armed")
WATCHDOG = protocol.STATE.value("watchdog_reset")
FAULT_RANGE = protocol.STATE.value("fault_range")


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 0.01
        return self.t


@pytest.fixture
def watch(tmp_path):
    writer = CaptureWriter(tmp_path / "w.csv", ["t_ms", "y"], {})
    flight = {"request": None}
    w = BoardWatch(writer, Clock(), lambda: flight["request"])
    w.flight = flight
    yield w
    writer.close()


def frame(w: BoardWatch, seq: int, t_ms: float, state: int = 0) -> None:
    w.telemetry(Frame("telemetry", 0x86, seq, {"state": state}), {"t_ms": t_ms, "y": 0.0})


def kinds(w: BoardWatch) -> list[str]:
    w.writer.close()
    return [(e["kind"], e["name"]) for e in read_capture(w.writer.path).events]


def test_the_clock_going_back_is_a_reboot(watch):
    for i, t in enumerate([1000, 1010, 1020, 10, 20]):
        frame(watch, i, t)
    assert len(watch.reboots) == 1 and "from t_ms 1020 to 10" in watch.reboots[0]["why"]
    assert kinds(watch) == [("reboot", "unknown")]


def test_a_boot_hello_then_the_new_clock_is_one_reboot(watch):
    frame(watch, 0, 5000)
    watch.board_event(BoardEvent("boot", text="reset cause watchdog"))
    frame(watch, 1, 10, WATCHDOG)                 # the reset board's first frame: clock back, watchdog bit
    frame(watch, 2, 20, WATCHDOG)
    assert len(watch.reboots) == 1 and watch.reboots[0]["reset_cause"] == "watchdog"


def test_the_watchdog_bit_appearing_is_a_reboot(watch):
    frame(watch, 0, 100)
    frame(watch, 1, 110, WATCHDOG)                # (a reset whose clock reading happened to be later)
    assert len(watch.reboots) == 1 and watch.reboots[0]["reset_cause"] == "watchdog"


def test_uptime_going_back_is_a_reboot_without_telemetry(watch):
    for seq, uptime in enumerate([4000, 5000, 30]):
        watch.counters_frame(Frame("counters", 0x87, seq, {"uptime_ms": uptime, "tx_dropped": 0}))
    assert len(watch.reboots) == 1 and "uptime went back from 5000 ms to 30 ms" in watch.reboots[0]["why"]


def test_the_armed_bit_lost_without_a_fault_is_a_reboot(watch):
    watch.board_event(BoardEvent("arm"))
    frame(watch, 0, 100, ARMED)
    frame(watch, 1, 110, ARMED)
    frame(watch, 2, 120, 0)
    assert len(watch.reboots) == 1 and "armed bit without a fault" in watch.reboots[0]["why"]


def test_a_disarm_the_host_asked_for_is_no_reboot(watch):
    watch.board_event(BoardEvent("arm"))
    frame(watch, 0, 100, ARMED)
    watch.flight["request"] = "disarm"            # frames read while DISARM awaits its ACK
    frame(watch, 1, 110, 0)
    watch.flight["request"] = None
    watch.board_event(BoardEvent("disarm"))
    frame(watch, 2, 120, 0)
    assert watch.reboots == []
    assert kinds(watch) == [("arm", "host"), ("disarm", "host")]


def test_a_fault_is_a_fault_and_a_disarm_not_a_reboot(watch):
    watch.board_event(BoardEvent("arm"))
    frame(watch, 0, 100, ARMED)
    frame(watch, 1, 110, FAULT_RANGE)
    frame(watch, 2, 120, FAULT_RANGE)
    assert watch.reboots == [] and watch.faults.raised == {"fault_range": 110}
    assert kinds(watch) == [("arm", "host"), ("fault", "fault_range"), ("disarm", "fault_range")]
