"""A host that floods the link: the real firmware on the emulated board, each request kind written
at the line's full rate for 10 s of board time while armed.

The board must come out as it went in: no reset (one boot marker, no boot HELLO), armed until the
flood stops (no disarm marker in between), its parameters unchanged, no missed control period
(COUNTERS.overruns 0 and one tick marker per period), and the heartbeat failsafe still disarming
within its timeout once the host falls silent. Every request reaches the board or is counted
missing (COUNTERS.rx_seq_gaps), and every kind but PARAM_SET is handled as fast as the line brings
it (no receive error at all); every frame the board sends reaches the host (no gap in the board's
numbering), so an answer the host did not get is one the board did not send: their number is the
board's COUNTERS.tx_replies_dropped, exactly.

The client is raw: frames from host/protocol.py's codec straight onto the pty, as fast as the link
takes them. "As fast as the link takes them" is measured on the board: the harness feeds the
UART at its byte time, and the client keeps a backlog queued (paced by the board's own frame
markers, so the harness's buffer never overflows); the test checks from the markers that the frames
arrived back to back at the line's rate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import pytest

from kappa.codegen import protocol as spec
from kappa.host.emulator import F_CPU_HZ
from kappa.host.protocol import Codec, Decoder
from support.firmware import build_default, f32, open_board

pytestmark = [pytest.mark.avr, pytest.mark.slow, pytest.mark.xdist_group("realtime")]  # see tests/conftest.py

MARK_BOOT, MARK_FRAME, MARK_DISARM, MARK_HB_LOST, MARK_ARM, MARK_TICK = 1, 4, 5, 6, 8, 11
FLOOD_S = 10.0                        # board time
TS = 0.002                            # the default sample time [s]
HEARTBEAT_S = 0.25                    # the default heartbeat_timeout [s]
#: UART0 at 115200 in U2X mode: UBRR0 = 16, 8 (16 + 1) cycles a bit; simavr 1.6 times a byte as
#: 11 bits (start, 8 data, a parity bit even with parity off, stop), a real UART as 10
BYTE_CYCLES = 11 * 8 * 17
#: The request kinds the board handles slower than the line brings them: a PARAM_SET re-derives
#: the controller's constants (about 13000 cycles with its answer) where its 11 bytes take 16456
#: cycles and the control period takes a sixth of the CPU. The surplus is lost in the receive
#: ring and counted (uart_errors, rx_seq_gaps); on a real UART (10 bits a byte) as well.
SLOWER_THAN_THE_LINE = {"param_set"}
#: Bytes a byte took at most, over BYTE_CYCLES, as the harness delivers them: simavr's UART takes
#: 64 bytes into its FIFO, and the harness refills it once it is empty, at its next service pass:
#: after at most 2048 instructions while the firmware is busy (measured 2 % slower than the
#: line), after up to 2 ms of board time while it sleeps (a disarmed board: measured 6 %).
LINE_SLACK = {"busy": 1.05, "disarmed": 1.10}
#: bytes the client keeps queued ahead of the board: 1.1 s of line time; at most twice that (and the
#: 2 % the estimate drifts) in the harness's 64 KiB buffer
BACKLOG_BYTES = 12000
WALL_LIMIT_S = 300                    # a flood takes 2-5 s of wall time (simavr runs 3-7x real time)

PARAM_ID = {"prediction_time": 0}     # the lever arm's tunable ids (checked against the manifest)
#: Each request kind: the fields of one request, and the answer (message, how many per request).
KINDS = {
    "hello_request": ({}, ("hello", 1)),
    "param_list": ({"start": 0}, ("param_info", None)),        # None: the table's length
    "param_get": ({"id": 0}, ("param_value", 1)),
    "param_set": ({"id": 0, "value": 0.15}, ("param_value", 1)),  # alternating 0.15 and 0.2
    "param_save": ({}, ("ack", 1)),
    "param_load": ({}, ("ack", 1)),
    "param_reset": ({}, ("ack", 1)),
    "arm": ({}, ("ack", 1)),
    "disarm": ({}, ("ack", 1)),
    "heartbeat": ({}, (None, 0)),
    "reference": ({"r": 0.1, "rd": 0.0, "rdd": 0.0}, (None, 0)),
    "pil_step": ({"flags": 0, "y": 0.0, "gyro": 0.0, "r": 0.1, "rd": 0.0, "rdd": 0.0}, ("pil_result", 1)),
    "counters_request": ({}, ("counters", 1)),
    "debug": ({"action": 2, "magic": spec.DEBUG_MAGIC ^ 0xFFFF}, ("ack", 1)),   # wrong magic: refused
}


def test_every_host_message_is_flooded():
    assert set(KINDS) == {m.name for m in spec.MESSAGES if m.sender == "host"}


@dataclass
class Flood:
    """What one flood did: frames written, frames the board answered with, and its markers."""

    sent: int = 0
    frames: list = field(default_factory=list)
    markers: list = field(default_factory=list)


class MarkerTail:
    """The board's GPIOR0 markers as they are written (the harness flushes every 2 ms of board
    time), parsed once each."""

    def __init__(self, emulated) -> None:
        self.emulated = emulated
        self.offset = 0
        self.markers: list[tuple[int, int]] = []

    def poll(self) -> list[tuple[int, int]]:
        text = self.emulated.markers_text()
        end = text.rfind("\n", self.offset) + 1
        for line in text[self.offset:end].splitlines():
            f = line.split()
            if len(f) == 2:
                self.markers.append((int(f[0]), int(f[1])))
        self.offset = max(self.offset, end)
        return self.markers


def frames_after(markers, cycle):
    return [c for c, v in markers if v == MARK_FRAME and c > cycle]


def flood(board, kind: str, tail: MarkerTail) -> Flood:
    """ARM, then write `kind` requests back to back until the board has received them for FLOOD_S
    of its time, keeping BACKLOG_BYTES queued; then fall silent (after one ARM where the flood was
    of DISARM) until the heartbeat failsafe disarms. Everything the board sends is decoded.

    The ARM goes in the same write as the first requests: the emulated board runs ahead of the
    host's clock while it idles, and would time out between an ARM and a flood sent later."""
    fields, _ = KINDS[kind]
    out = Flood()
    values = (0.15, 0.2)              # param_set: alternate, ending on the value in force
    wire_len = len(Codec().encode(kind, **fields))
    board.frame_listeners.append(out.frames.append)
    deadline = time.monotonic() + WALL_LIMIT_S
    arm = board.codec.encode("arm")
    start = None
    try:
        while True:
            assert time.monotonic() < deadline, f"the flood took more than {WALL_LIMIT_S} s of wall time"
            markers = tail.poll()
            if start is None and arm is None:
                start = next((c for c, v in markers if v == MARK_ARM), None)
            received = frames_after(markers, start) if start is not None else []
            if received and received[-1] - received[0] >= FLOOD_S * F_CPU_HZ and out.sent % 2 == 0:
                break
            # what the UART has taken by now, at one byte per BYTE_CYCLES since the first frame
            # (a request the board then loses is gone from the queue all the same)
            taken = (markers[-1][0] - received[0]) // BYTE_CYCLES if received else 0
            backlog = out.sent * wire_len - taken
            if backlog < BACKLOG_BYTES:
                batch = []
                for _ in range((2 * BACKLOG_BYTES - backlog) // wire_len):
                    f = dict(fields, value=values[out.sent % 2]) if kind == "param_set" else fields
                    batch.append(board.codec.encode(kind, **f))
                    out.sent += 1
                board.write((arm or b"") + b"".join(batch))
                arm = None
            board.pump(0.002)
        if kind == "disarm":
            board.send("arm")         # armed again for the failsafe
        while not [c for c, v in tail.poll() if v == MARK_HB_LOST and c > start]:
            assert time.monotonic() < deadline, "the board never disarmed after the flood"
            board.pump(0.01)
        time.sleep(0.2)
        while board.pump(0.05):
            pass
    finally:
        board.frame_listeners.remove(out.frames.append)
    board.discard()
    out.markers = list(tail.markers)
    return out


@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_flood_at_line_rate_leaves_the_board_as_it_was(fw, kind):
    fields, (answer, per_request) = KINDS[kind]
    with open_board(fw) as b:
        emulated = b.transport.board
        assert b.param_id("prediction_time") == PARAM_ID["prediction_time"]
        assert b.param_get("heartbeat_timeout") == pytest.approx(HEARTBEAT_S)
        before = {p.name: p.value for p in b.param_list()}
        count = len(before)
        hello0, c0 = b.hello(), b.counters()
        tail = MarkerTail(emulated)
        b.discard()
        seq_gaps0 = b.decoder.counters["seq_gaps"]
        result = flood(b, kind, tail)
        c1 = b.counters()
        hello1 = b.hello()
        after = {p.name: p.value for p in b.param_list()}
        host_gaps, host_bad = b.decoder.counters["seq_gaps"] - seq_gaps0, b.decoder.bad_frames
    markers = result.markers
    arm = min(c for c, v in markers if v == MARK_ARM)
    lost = next(c for c, v in markers if v == MARK_HB_LOST and c > arm)
    acks = [f for f in result.frames if f.name == "ack" and f["request_id"] == spec.message("arm").id]
    assert spec.STATUS.name_of(acks[0]["status"]) == "ok"

    # no reset
    boot_hellos = [f for f in result.frames if f.name == "hello" and f["request_seq"] == 0xFFFF]
    assert [v for _, v in markers].count(MARK_BOOT) == 1 and not boot_hellos
    assert hello1.reset_cause == hello0.reset_cause and not hello1.watchdog_reset

    # every request taken or counted missing; every frame the board sent reached the host
    extra = 3 if kind == "disarm" else 2      # the ARM(s) and the COUNTERS request; u16 counters
    taken = (c1["rx_frames"] - c0["rx_frames"] - extra) % 65536
    missing = (c1["rx_seq_gaps"] - c0["rx_seq_gaps"]) % 65536
    assert (taken + missing) % 65536 == result.sent % 65536
    if kind not in SLOWER_THAN_THE_LINE:
        assert missing == c1["uart_errors"] == 0 and taken == result.sent
        assert all(c1[name] == 0 for name in spec.BAD_FRAME_COUNTERS)
    assert host_gaps == host_bad == 0

    # at line rate: the requests went through the UART back to back, for 10 s of board time
    received = frames_after(markers, arm)[:taken]
    first, last = received[0], received[-1]
    wire_len = len(Codec().encode(kind, **fields))
    per_byte = (last - first) / ((result.sent - 1) * wire_len)
    assert (last - first) / F_CPU_HZ >= FLOOD_S
    slack = LINE_SLACK["disarmed" if kind == "disarm" else "busy"]
    assert BYTE_CYCLES <= per_byte <= BYTE_CYCLES * slack, per_byte

    # armed throughout (DISARM disarms at the first one, as asked), then disarmed by the failsafe
    # within its timeout of the last frame
    disarms = [c for c, v in markers if v == MARK_DISARM and arm < c <= last]
    if kind == "disarm":
        assert first <= disarms[0] <= first + 2000                # at the first DISARM's dispatch
    else:
        assert not disarms, "disarmed during the flood"
    last_heard = max(c for c, v in markers if v == MARK_FRAME and c < lost)
    silent_s = (lost - last_heard) / F_CPU_HZ
    assert HEARTBEAT_S <= silent_s <= HEARTBEAT_S + 2 * TS, silent_s
    assert not hello1.armed and sorted(hello1.state_names) == ["eeprom_defaults", "fault_heartbeat"]

    # the control period kept: no overrun, one tick per period from the arm to the failsafe
    assert c1["overruns"] == 0 and "overrun" not in hello1.state_names
    ticks = [c for c, v in markers if v == MARK_TICK and arm <= c <= lost]
    period = TS * F_CPU_HZ
    jitter = max(abs(t1 - t0 - period) for t0, t1 in zip(ticks, ticks[1:]))
    assert len(ticks) == round((ticks[-1] - ticks[0]) / period) + 1
    assert jitter <= TICK_JITTER_CYCLES, jitter

    # parameters as before; a PARAM_SET flood leaves the value of the last one taken, which the
    # last answer tells (the board always sends the newest answer), the one in force before
    # where no request was lost
    if kind == "param_set":
        applied = [f for f in result.frames if f.name == "param_value"][-1]["value"]
        assert after["prediction_time"] == applied and applied in (f32(0.15), f32(0.2))
        assert missing or applied == f32(0.2)
        after["prediction_time"] = before["prediction_time"]
    assert after == before

    # every answer not received is one the board counted as dropped
    dropped = (c1["tx_replies_dropped"] - c0["tx_replies_dropped"]) % 65536
    seen = sum(1 for f in result.frames if f.name == answer and
               (answer != "ack" or f["request_id"] == spec.message(kind).id) and
               (answer != "hello" or f["request_seq"] != 0xFFFF))
    if kind == "arm":
        seen -= 1                     # the first ACK answers the ARM that started the flood
    expected = taken * (count if per_request is None else per_request)
    print(f"{kind}: {result.sent} requests ({missing} lost, {c1['uart_errors']} bytes), {seen} of "
          f"{expected} answers, {dropped} dropped, {c1['tx_dropped']} telemetry dropped, "
          f"{(last - first) / F_CPU_HZ:.2f} s at {per_byte:.0f} cycles/byte, tick jitter {jitter} cycles")
    assert (expected - seen) % 65536 == dropped               # COUNTERS wrap at 2^16
    assert seen > 0 or answer is None


#: Largest deviation of a tick's start from one period after the previous one, in cycles: the
#: interrupt latency behind the sections that hold the control period back (the publish of a
#: PARAM_SET's derived constants, ARM's observer start) and the nested UART interrupts. A twentieth
#: of the period.
TICK_JITTER_CYCLES = 1600
