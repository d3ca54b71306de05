"""Failsafes of the real firmware on the emulated board: heartbeat loss, a hung loop (watchdog),
NaN in the step; output is zero unless armed. Each on the float32 and on the fixed-point build."""

from __future__ import annotations

import math
import time

import pytest

from kappa.host import firmware
from kappa.host.board import BoardRefused
from kappa.host.emulator import F_CPU_HZ
from support.firmware import build_default, open_board

pytestmark = [pytest.mark.avr, pytest.mark.xdist_group("realtime")]  # see tests/conftest.py

MARK_BOOT, MARK_FRAME, MARK_DISARM, MARK_HB_LOST, MARK_NAN, MARK_ARM = 1, 4, 5, 6, 7, 8
TS = 0.002


@pytest.fixture(scope="module", params=["float", "fixed"])
def fw(request):
    """Each failsafe on both builds: the float32 and the fixed-point controller."""
    return build_default() if request.param == "float" else firmware.build(numeric="fixed")


def wait_for(predicate, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_heartbeat_loss_zeroes_torque_within_two_periods(fw):
    timeout = 0.1
    with open_board(fw) as b:
        emulated = b.transport.board
        b.param_set("heartbeat_timeout", timeout)
        b.param_set("telemetry_decimation", 1)
        b.arm()                                             # then silence
        wait_for(lambda: MARK_HB_LOST in [v for _, v in emulated.markers()])
        markers = emulated.markers()
        lost = next(c for c, v in markers if v == MARK_HB_LOST)
        disarm = max(c for c, v in markers if v == MARK_DISARM and c <= lost)
        last_frame = max(c for c, v in markers if v == MARK_FRAME and c < disarm)
        silent_s = (disarm - last_frame) / F_CPU_HZ
        assert timeout <= silent_s <= timeout + 2 * TS, silent_s
        h = b.hello()
        assert not h.armed and "fault_heartbeat" in h.state_names
        rows = b.telemetry(count=80)
    armed = [r for r in rows if r["state"] & 1]
    after = [r for r in rows if not r["state"] & 1 and r["t_ms"] > armed[-1]["t_ms"]]
    assert armed and all(r["u"] != 0.0 for r in armed)      # step reference: torque while armed
    assert after and all(r["u"] == 0.0 for r in after)


def test_fault_latched_until_disarm(fw):
    with open_board(fw) as b:
        b.param_set("heartbeat_timeout", 10.0)
        b.arm()
        with pytest.raises(BoardRefused, match="armed"):
            b.pil_step(0.0, 0.0, 0.0, 0.0, 0.0)            # PIL only while disarmed
        b.disarm()
        b.arm()
        b.disarm()
        assert b.hello().state_names == ["eeprom_defaults"]


def test_nan_in_the_loop_gives_torque_zero_and_fault(fw):
    with open_board(fw) as b:
        emulated = b.transport.board
        b.param_set("heartbeat_timeout", 10.0)
        b.arm()
        assert b.debug("poison") == "ok"                  # the next measurement is NaN
        wait_for(lambda: MARK_NAN in [v for _, v in emulated.markers()])
        h = b.hello()
        assert not h.armed and "fault_nan" in h.state_names
        with pytest.raises(BoardRefused, match="fault"):
            b.arm()
        b.disarm()                                         # clears the latch
        b.arm()
        b.disarm()
        markers = emulated.markers()
    nan = next(c for c, v in markers if v == MARK_NAN)
    assert any(v == MARK_DISARM and 0 <= nan - c < 2000 for c, v in markers)


def test_nan_in_pil_step_gives_torque_zero_and_fault(fw):
    with open_board(fw) as b:
        ok = b.pil_step(0.1, 0.0, 0.5, 0.0, 0.0, reset=True)
        assert ok["u"] != 0.0 and not ok["state"] & 0x02
        for bad in ({"y": math.nan}, {"r": math.inf}, {"rdd": -math.inf}):
            args = {"y": 0.1, "gyro": 0.0, "r": 0.5, "rd": 0.0, "rdd": 0.0, **bad}
            res = b.pil_step(**args)
            assert res["u"] == 0.0 and res["state"] & 0x02
        b.disarm()
        assert not b.pil_step(0.1, 0.0, 0.5, 0.0, 0.0)["state"] & 0x02


def test_hung_loop_is_reset_by_the_watchdog_and_boots_disarmed(fw):
    with open_board(fw) as b:
        emulated = b.transport.board
        b.param_set("heartbeat_timeout", 10.0)
        b.arm()
        assert b.hello().armed
        booted = len(b.boots())
        assert b.debug("hang") == "ok"
        wait_for(lambda: len(b.boots()) > booted)          # the boot HELLO after the reset
        h = b.boots()[-1]
        assert h.watchdog_reset and "watchdog_reset" in h.state_names and not h.armed
        again = b.hello()
        assert again.watchdog_reset and not again.armed
        boots = [c for c, v in emulated.markers() if v == MARK_BOOT]
        hang = max(c for c, v in emulated.markers() if v == MARK_FRAME and c < boots[-1])
    assert len(boots) == 2
    assert 0.1 < (boots[-1] - hang) / F_CPU_HZ < 0.2      # WDTO_120MS (simavr: 128 ms)
