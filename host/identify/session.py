"""Run the identification excitation on a board and record it (the online half of `kappa identify`).

The session sets the excitation's reference and the conservative law (sim.identification's
Excitation: reference_mode 2 with its amplitude and frequency, a longer prediction time, a lower
torque limit, never higher than the one in force) and the telemetry rate the link can carry, arms, records the telemetry with host.telemetry_capture's `capture` (the same file
`kappa telemetry capture` writes, with its events and summary) until the board's own clock has run
for the duration, disarms, and puts the settings back as they were. Nothing else is changed: the
heartbeat timeout, the range and NaN faults and the watchdog stay as the board has them, and the
capture's heartbeats keep the armed board alive. A fault or reboot during the run stops it, and the
session says so rather than fitting what was recorded.
"""

from __future__ import annotations

import math
import struct
import time
from pathlib import Path

from kappa.codegen import protocol as proto
from kappa.host.board import _WIRE_TYPES, Board
from kappa.host.telemetry_capture import FaultLog, capture, capture_metadata, reboot_line
from kappa.sim.identification.excitation import Excitation
from kappa.sim.identification.record import IdentificationError

ARMED = proto.STATE.value("armed")
#: the wall-clock allowance beyond the board time asked for (a slow link, an emulator under load)
WALL_FACTOR, WALL_EXTRA_S = 4.0, 20.0
#: share of the board-to-host bytes the telemetry may take during the excitation (the rest: the
#: answers to the few requests made while recording; heartbeats go the other way). 0.85 keeps a
#: frame every 3 periods at 2 ms and 115200 baud for the lever arm's 49-byte record (81 % of the
#: link), which the fit needs (every 4: b came out 0.94 % off, outside its interval).
LINK_SHARE = 0.85
#: bytes of a TELEMETRY frame besides its record: state, msg id, seq, CRC, COBS overhead, delimiter
FRAME_OVERHEAD = 7


def telemetry_decimation(board: Board, baudrate: int, sample_time: float) -> int:
    """The fewest control periods per frame the link carries at LINK_SHARE of its bytes (8N1: ten
    bits a byte): every frame the board sends is a torque the fit need not interpolate. Measured
    on the emulated lever arm: every 5 periods, the fitted inertia came out 0.4-0.6 % off (the
    torques of the four periods between two frames are unknown, and the fitted input delay with
    them); every 3, within its interval."""
    record = sum(struct.calcsize("<" + _WIRE_TYPES[f["type"]]) for f in board.manifest["telemetry"])
    frame_s = (record + FRAME_OVERHEAD) * 10.0 / baudrate
    return max(1, math.ceil(frame_s / LINK_SHARE / sample_time - 1e-9))


def run_excitation(board: Board, excitation: Excitation, duration_s: float, path: Path,
                   baudrate: int = 115200) -> dict:
    """Record `duration_s` seconds of board time of the excitation into `path` (.csv/.mcap);
    returns the capture's summary. IdentificationError if the board faulted, rebooted or stopped
    sending before the end."""
    settings = excitation.board_settings()
    sample_time = board.param_get("sample_time")
    settings["telemetry_decimation"] = telemetry_decimation(board, baudrate, sample_time)
    before = {name: board.param_get(name) for name in settings}
    settings["torque_limit"] = min(settings["torque_limit"], before["torque_limit"])   # never raised
    seen = {"t_ms": None, "t0": None, "armed": False}

    def watch(frame) -> None:
        if frame.name != "telemetry" or board.layout is None:
            return
        t_ms = board.layout.decode(frame["record"])["t_ms"]
        armed = bool(frame["state"] & ARMED)
        if armed and seen["t0"] is None:
            seen["t0"] = t_ms
        seen["armed"] = armed
        seen["t_ms"] = t_ms

    wall_end = time.monotonic() + WALL_FACTOR * duration_s + WALL_EXTRA_S
    armed_once = {"yes": False}

    def done() -> bool:
        if seen["armed"]:
            armed_once["yes"] = True
        if armed_once["yes"] and not seen["armed"]:
            return True                      # the board disarmed itself: a fault (the summary says)
        if seen["t0"] is not None and seen["t_ms"] is not None and seen["t_ms"] - seen["t0"] >= 1000.0 * duration_s:
            return True
        return time.monotonic() > wall_end

    try:
        for name, value in settings.items():
            board.param_set(name, value)
        meta = capture_metadata(board, board.hello())
        meta["identify.excitation"] = excitation.describe()
        board.frame_listeners.append(watch)
        try:
            summary = capture(board, path, None, meta, arm=True, until=done)
        finally:
            board.frame_listeners.remove(watch)
    finally:
        for name, value in before.items():
            try:
                board.param_set(name, value)
            except Exception:   # noqa: BLE001 - the board may be gone; the error that matters is raised
                pass
    problems = [f"the board raised {FaultLog.describe(f['fault'], f['t_ms'])}" for f in summary["fault_list"]]
    problems += [reboot_line(r) for r in summary["reboot_list"]]
    if problems:
        raise IdentificationError(f"the excitation stopped: {problems[0]}; {path} keeps the record, no parameters"
                                  " identified")
    if seen["t0"] is None or seen["t_ms"] - seen["t0"] < 1000.0 * duration_s * 0.95:
        got = 0.0 if seen["t0"] is None else (seen["t_ms"] - seen["t0"]) / 1000.0
        raise IdentificationError(f"the excitation stopped early: {got:.2f} s of board time recorded, {duration_s:g} s"
                                  f" asked for ({path} keeps it)")
    return summary
