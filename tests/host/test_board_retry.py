"""A link that recovers: the first answer of each kind the board sends is corrupted on its way
to the host (a wrapper around the host's end of the link; the firmware is the real one on the
emulated board), and every request still succeeds, with the resend counted; a resent SET does
not apply twice in a way that matters; a lost answer during a capture's start-up does not
abort it. PIL_STEP and DEBUG are never resent (the board cannot tell a resend from a new
request): a lost PIL_RESULT fails in one clear line."""

from __future__ import annotations

import pytest
from cobs import cobs

from kappa.codegen import protocol
from kappa.host.board import BoardTimeout
from support.firmware import build_default, open_board

pytestmark = [pytest.mark.avr, pytest.mark.xdist_group("realtime")]  # see tests/conftest.py

TIMEOUT_S = 3.0     # per request, shared by its 3 tries: 1 s each


class FirstAnswerCorrupter:
    """The host's end of the link, corrupting the first frame of each kind in `kinds` the board
    sends (one byte flipped inside the frame: the host's decoder drops it as a bad CRC or bad
    COBS, as it would a frame hit by noise). Whole frames are passed on as they complete."""

    def __init__(self, serial, kinds: set[str]) -> None:
        object.__setattr__(self, "_serial", serial)
        object.__setattr__(self, "_pending", bytearray())
        object.__setattr__(self, "_out", bytearray())
        object.__setattr__(self, "kinds", set(kinds))
        object.__setattr__(self, "corrupted", [])

    def __getattr__(self, name):
        return getattr(self._serial, name)

    def __setattr__(self, name, value):
        setattr(self._serial, name, value)

    @property
    def in_waiting(self) -> int:
        return len(self._out) + self._serial.in_waiting

    def read(self, n=1):
        self._pending.extend(self._serial.read(max(n, self._serial.in_waiting)))
        while (end := self._pending.find(0)) >= 0:
            frame = bytes(self._pending[:end + 1])
            del self._pending[:end + 1]
            self._out.extend(self._maybe_corrupt(frame))
        data = bytes(self._out[:n])
        del self._out[:n]
        return data

    def _maybe_corrupt(self, frame: bytes) -> bytes:
        try:
            body = cobs.decode(frame[:-1])
        except cobs.DecodeError:
            return frame
        msg = protocol.message_by_id(body[0]) if body else None
        if msg is None or msg.name not in self.kinds:
            return frame
        self.kinds.discard(msg.name)
        self.corrupted.append(msg.name)
        damaged = bytearray(frame)
        i = len(damaged) // 2
        damaged[i] = damaged[i] ^ 0x55 or 0xAA
        return bytes(damaged)


@pytest.fixture(scope="module")
def fw():
    return build_default()


def corrupted_board(fw, kinds, **kwargs):
    board = open_board(fw, timeout=TIMEOUT_S, **kwargs)
    board.check()                                  # the link is up before the first answer is touched
    link = FirstAnswerCorrupter(board.serial, kinds)
    board.serial = link
    return board, link


def test_each_request_kind_recovers_from_a_lost_first_answer(fw, tmp_path):
    kinds = {"hello", "param_value", "param_info", "ack", "counters"}
    board, link = corrupted_board(fw, kinds, eeprom=tmp_path / "e.bin")
    with board:
        assert board.hello().spec_name == "lever_arm"                  # HELLO lost once
        assert board.retries["hello_request"] == 1
        assert board.param_get("prediction_time") == pytest.approx(0.2)  # PARAM_VALUE lost once
        assert board.retries["param_get"] == 1
        rows = board.param_list()                                      # the first PARAM_INFO lost
        assert [r.index for r in rows] == list(range(len(rows)))
        assert len(rows) == len(board.manifest["parameters"]) + len(protocol.BOARD_PARAMS)
        assert board.retries["param_list"] == 1
        board.save()                                                   # the first ACK lost
        assert board.retries["param_save"] == 1
        assert board.counters()["rx_bad_crc"] == 0                     # COUNTERS lost once
        assert board.retries["counters_request"] == 1
        for command in (board.load, board.reset_params, board.arm, board.disarm):
            command()                                                  # their ACKs arrive: no resend
        assert sorted(link.corrupted) == sorted(kinds)
        assert board.retry_count == 5
        assert board.decoder.bad_frames == 5                           # each corrupted answer was dropped


#: frames the board receives for each case: the command twice (its first answer lost), and for
#: SET the host's read-back GET and the test's own GET
FRAMES = {"arm": 2, "param_load": 2, "param_reset": 2, "param_set": 2 + 1 + 1, "disarm": 2}


@pytest.mark.parametrize("command", list(FRAMES))
def test_a_resent_command_applies_once_in_effect(fw, tmp_path, command):
    """The answer to the command is lost, so it is sent again: the board runs it twice, and the
    state it leaves is the state of running it once (the firmware's ARM does nothing to an
    armed board; SET sends the absolute value again; the host reads a resent SET back)."""
    board = open_board(fw, timeout=TIMEOUT_S, eeprom=tmp_path / "e.bin")
    with board:
        board.check()
        board.param_set("heartbeat_timeout", 10.0)
        board.save()                                    # LOAD needs an image
        if command == "disarm":
            board.arm()
        link = FirstAnswerCorrupter(board.serial, {"param_value" if command == "param_set" else "ack"})
        board.serial = link
        before = board.counters()["rx_frames"]          # counts its own request
        if command == "param_set":
            assert board.param_set("prediction_time", 0.3) == pytest.approx(0.3)
            assert board.param_get("prediction_time") == pytest.approx(0.3)
        else:
            {"arm": board.arm, "disarm": board.disarm, "param_load": board.load,
             "param_reset": board.reset_params}[command]()
        received = board.counters()["rx_frames"] - before - 1
        assert board.retries == {command: 1} and len(link.corrupted) == 1
        assert received == FRAMES[command]               # a real resend reached the board
        assert board.hello().armed == (command == "arm")
        if command == "arm":
            board.disarm()


def test_a_lost_answer_during_start_up_does_not_abort_a_capture(fw, tmp_path):
    from kappa.host.telemetry_capture import capture, capture_metadata

    board, link = corrupted_board(fw, {"param_info", "ack"}, eeprom=tmp_path / "e.bin", realtime=True)
    with board:
        board.param_set("heartbeat_timeout", 10.0)
        meta = capture_metadata(board, board.hello())         # its first PARAM_INFO is lost
        summary = capture(board, tmp_path / "cap.csv", 0.5, meta, arm=True)  # its ARM's ACK is lost
    assert sorted(link.corrupted) == ["ack", "param_info"]
    assert summary["retries"] == 1                           # the ARM (PARAM_LIST's was before it)
    assert board.retries == {"param_list": 1, "arm": 1}
    assert summary["frames"] > 10 and summary["lost_frames"] == 1    # the corrupted ACK, by its seq
    assert summary["reboots"] == 0, summary["reboot_list"]


def test_pil_step_is_never_resent(fw, tmp_path):
    board, link = corrupted_board(fw, {"pil_result"}, eeprom=tmp_path / "e.bin")
    with board:
        before = board.counters()["rx_frames"]
        with pytest.raises(BoardTimeout, match="no PIL_RESULT from the board in answer to PIL_STEP: 1 try"):
            board.pil_step(0.1, 0.0, 0.5, 0.0, 0.0, reset=True)
        assert board.counters()["rx_frames"] - before == 2     # one PIL_STEP, one COUNTERS
        assert board.retry_count == 0
