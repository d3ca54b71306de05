"""The kappa protocol over CAN, through python-can: `--port can:<interface>:<channel>`.

The CAN link carries the same byte stream as the serial link (COBS frames ending in 0x00,
firmware/PROTOCOL.md), cut into classic CAN frames (firmware/PROTOCOL_CAN.md)::

    host -> board   standard id 0x500 + 2 * node     (node 0..63, default 1: 0x502)
    board -> host   standard id 0x500 + 2 * node + 1 (default 0x503)
    data[0]         SOF << 7 | seq     seq: 7 bits, +1 per CAN frame and direction
    data[1:dlc]     the next 1..7 bytes of the stream; a chunk ends at a frame's 0x00, so
                    every protocol frame starts a CAN frame, flagged SOF

A receiver that sees seq jump (CAN frames lost) ends the partial protocol frame with a 0x00 (the
protocol decoder counts a bad frame) and drops chunks up to the next SOF: a loss always shows as
a counted bad frame or a sequence gap, never as a frame spliced from two.

URLs (`open_can`)::

    can:virtual:NAME            python-can's in-process virtual bus, channel NAME
    can:socketcan:vcan0         SocketCAN interface vcan0 (or can0, ...)
    can:<interface>:<channel>   any python-can interface (pcan, kvaser, slcan, ...)
    can:sim                     start the host build of the CAN firmware (host.can_sim) on a
                                private virtual bus and connect to it
    ...?node=N&bitrate=B        node id (default 1); bit rate for interfaces that set one

python-can is imported only when a CAN URL is opened. `python -m kappa.host.can_transport --dbc FILE`
writes a DBC of the two ids for CAN tools (cantools), as `firmware/kappa_can.dbc`.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qsl

from kappa.codegen import paths
from kappa.host.transport import Transport, TransportError

__all__ = ["CanTransport", "CanStream", "CanUrl", "ChunkDecoder", "ChunkEncoder", "parse_url", "open_can",
           "can_ids", "dbc_database", "ID_BASE", "SOF", "SEQ_MASK", "CHUNK", "DEFAULT_NODE",
           "DEFAULT_BITRATE", "DBC_PATH"]

#: firmware/src/can_link.h: CAN_LINK_ID_BASE, CAN_LINK_SOF, CAN_LINK_SEQ_MASK, CAN_LINK_CHUNK
ID_BASE = 0x500
SOF = 0x80
SEQ_MASK = 0x7F
CHUNK = 7
DEFAULT_NODE = 1
MAX_NODE = 63
DEFAULT_BITRATE = 500_000
DBC_PATH = paths.FIRMWARE_DIR / "kappa_can.dbc"
SEND_TIMEOUT_S = 1.0


def can_ids(node: int = DEFAULT_NODE) -> tuple[int, int]:
    """(host -> board id, board -> host id) of `node`."""
    if not 0 <= node <= MAX_NODE:
        raise ValueError(f"CAN node {node} outside 0..{MAX_NODE}")
    return ID_BASE + 2 * node, ID_BASE + 2 * node + 1


class ChunkEncoder:
    """Cuts a byte stream into CAN payloads (header byte + up to 7 bytes, never past a 0x00)."""

    def __init__(self) -> None:
        self.seq = 0
        self._sof = True

    def encode(self, data: bytes) -> list[bytes]:
        out = []
        i = 0
        while i < len(data):
            end = data.find(0, i, i + CHUNK)
            n = CHUNK if end < 0 else end - i + 1
            piece = data[i:i + n]
            out.append(bytes([self.seq | (SOF if self._sof else 0)]) + piece)
            self._sof = piece[-1] == 0
            self.seq = (self.seq + 1) & SEQ_MASK
            i += len(piece)
        return out


@dataclass
class ChunkDecoder:
    """Reassembles the byte stream from CAN payloads (the receiver of can_link.c, in Python).

    Counters: chunks received, lost (missing by seq, modulo 128 per gap), bad (no header byte),
    skipped (chunks of a frame whose start was lost, or before the first frame start)."""

    chunks: int = 0
    lost: int = 0
    bad: int = 0
    skipped: int = 0
    _expect: int | None = field(default=None, repr=False)
    _skip: bool = field(default=True, repr=False)     # joined mid-stream: wait for a SOF
    _abort: bool = field(default=False, repr=False)

    def feed(self, payload: bytes) -> bytes:
        if not payload:
            self.bad += 1
            return b""
        self.chunks += 1
        head = payload[0]
        seq = head & SEQ_MASK
        if self._expect is not None and seq != self._expect:
            self.lost += (seq - self._expect) & SEQ_MASK
            self._abort = self._skip = True
        self._expect = (seq + 1) & SEQ_MASK
        if head & SOF:
            self._skip = False
        if self._skip:
            self.skipped += 1
            return b""
        out = (b"\x00" if self._abort else b"") + bytes(payload[1:])
        self._abort = False
        return out

    def counters(self) -> dict[str, int]:
        return {"chunks": self.chunks, "lost": self.lost, "bad": self.bad, "skipped": self.skipped}


@dataclass(frozen=True)
class CanUrl:
    interface: str
    channel: str
    node: int = DEFAULT_NODE
    bitrate: int | None = None

    @property
    def ids(self) -> tuple[int, int]:
        return can_ids(self.node)


def parse_url(url: str) -> CanUrl:
    """`can:<interface>:<channel>[?node=N&bitrate=B]` (the channel may contain ':'), or `can:sim`."""
    if not url.startswith("can:"):
        raise TransportError(f"not a CAN URL: {url!r}")
    rest, _, query = url[4:].partition("?")
    try:
        opts = dict(parse_qsl(query, strict_parsing=True)) if query else {}
    except ValueError:
        raise TransportError(f"bad options in {url!r}: use ?node=N&bitrate=B") from None
    unknown = sorted(set(opts) - {"node", "bitrate"})
    if unknown:
        raise TransportError(f"unknown CAN URL option(s) {', '.join(unknown)} in {url!r}: use node, bitrate")
    interface, _, channel = rest.partition(":")
    if interface == "sim" and not channel:
        channel = ""
    elif not interface or not channel:
        raise TransportError(f"bad CAN URL {url!r}: use can:<interface>:<channel>, e.g. can:socketcan:vcan0"
                             " or can:virtual:NAME")
    try:
        node = int(opts.get("node", str(DEFAULT_NODE)), 0)
        bitrate = int(opts["bitrate"]) if "bitrate" in opts else None
        can_ids(node)
    except ValueError as exc:
        raise TransportError(f"bad CAN URL {url!r}: {exc}") from None
    return CanUrl(interface, channel, node, bitrate)


class CanStream:
    """The pyserial subset host.board.Board uses (read, write, in_waiting, timeout), over a bus."""

    def __init__(self, bus, tx_id: int, rx_id: int, timeout: float | None = 0.05) -> None:
        import can

        self._can = can
        self.bus = bus
        self.tx_id = tx_id
        self.rx_id = rx_id
        self.timeout = timeout
        self.encoder = ChunkEncoder()
        self.decoder = ChunkDecoder()
        self.sent = 0
        self._rx = bytearray()
        self.is_open = True

    def _receive(self, timeout: float | None) -> bool:
        """Take one CAN frame off the bus (waiting up to timeout); False if none came."""
        try:
            msg = self.bus.recv(timeout=timeout)
        except self._can.CanError as exc:
            raise TransportError(f"CAN receive failed: {exc}") from None
        if msg is None:
            return False
        if (msg.arbitration_id == self.rx_id and not msg.is_extended_id and not msg.is_remote_frame
                and not msg.is_error_frame):
            self._rx += self.decoder.feed(bytes(msg.data))
        return True

    @property
    def in_waiting(self) -> int:
        while self._receive(0.0):
            pass
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        deadline = None if self.timeout is None else time.monotonic() + self.timeout
        while len(self._rx) < size:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                while len(self._rx) < size and self._receive(0.0):
                    pass
                break
            self._receive(left)
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def write(self, data: bytes) -> int:
        for payload in self.encoder.encode(bytes(data)):
            msg = self._can.Message(arbitration_id=self.tx_id, is_extended_id=False, data=payload)
            deadline = time.monotonic() + SEND_TIMEOUT_S
            while True:
                try:
                    self.bus.send(msg, timeout=SEND_TIMEOUT_S)
                    break
                except self._can.CanOperationError as exc:    # e.g. ENOBUFS: the queue is full
                    if time.monotonic() > deadline:
                        raise TransportError(f"CAN send failed: {exc}") from None
                    time.sleep(0.001)
                except self._can.CanError as exc:
                    raise TransportError(f"CAN send failed: {exc}") from None
            self.sent += 1
        return len(data)

    def reset_input_buffer(self) -> None:
        while self._receive(0.0):
            pass
        self._rx.clear()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self.bus.shutdown()


@dataclass
class CanTransport(Transport):
    """A Transport whose `serial` is a CanStream; `board` is the CanSimBoard behind `can:sim`."""

    can_url: CanUrl | None = None

    @property
    def bus(self):
        return self.serial.bus

    def link_counters(self) -> dict[str, int]:
        """What the CAN layer saw: chunks in, lost, bad, skipped, and chunks sent."""
        return {**self.serial.decoder.counters(), "sent": self.serial.sent}


def open_can(url: str, timeout: float = 0.05, *, eeprom: Path | str | None = None) -> CanTransport:
    """Open a CAN URL (see the module doc). eeprom applies to `can:sim` only (kept in that file)."""
    target = parse_url(url)
    try:
        import can
    except ImportError:
        raise TransportError("CAN needs python-can: pip install python-can") from None
    board = None
    if target.interface == "sim":
        from kappa.host.can_sim import CanSimBoard

        board = CanSimBoard(node=target.node, eeprom=eeprom)
        target = CanUrl("virtual", board.channel, target.node)
    tx_id, rx_id = target.ids
    kwargs = {"bitrate": target.bitrate} if target.bitrate else {}
    try:
        bus = can.Bus(interface=target.interface, channel=target.channel,
                      can_filters=[{"can_id": rx_id, "can_mask": 0x7FF, "extended": False}], **kwargs)
    except (can.CanError, ValueError, OSError, ImportError, NotImplementedError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise TransportError(f"cannot open {url}: {msg}") from None
    transport = CanTransport(url, CanStream(bus, tx_id, rx_id, timeout), board, can_url=target)
    if board is not None:                 # started after the bus opened: its boot HELLO arrives
        from kappa.host.can_sim import CanSimError

        try:
            board.start()
        except CanSimError as exc:
            transport.board = None
            transport.close()
            raise TransportError(f"cannot start the CAN board simulation: {exc}") from None
    return transport


def dbc_database(node: int = DEFAULT_NODE):
    """A cantools Database of the two ids of `node`: header (sof, seq) and the 7 stream bytes."""
    from cantools.database import Database, Message, Node, Signal

    def signals() -> list:
        sig = [Signal("seq", start=0, length=7, comment="CAN frame counter of this direction (mod 128)"),
               Signal("sof", start=7, length=1, comment="1: this frame starts a protocol frame")]
        sig += [Signal(f"byte{i}", start=8 * i, length=8,
                       comment=f"stream byte {i} (present when DLC > {i}; COBS data, 0x00 ends a frame)")
                for i in range(1, CHUNK + 1)]
        return sig

    to_board, to_host = can_ids(node)
    messages = [
        Message(frame_id=to_board, name=f"KAPPA_HOST_TO_BOARD_N{node}", length=8, senders=["HOST"],
                signals=signals(), comment="kappa protocol bytes, host to board (DLC 2..8)"),
        Message(frame_id=to_host, name=f"KAPPA_BOARD_TO_HOST_N{node}", length=8, senders=["BOARD"],
                signals=signals(), comment="kappa protocol bytes, board to host (DLC 2..8)"),
    ]
    for m in messages:
        for s in m.signals:
            s.receivers.append("BOARD" if m.senders == ["HOST"] else "HOST")
    return Database(messages=messages, nodes=[Node("HOST"), Node("BOARD")], version="kappa-can-1")


def render_dbc(node: int = DEFAULT_NODE) -> str:
    return dbc_database(node).as_dbc_string().replace("\r\n", "\n")   # LF: diff-friendly


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m kappa.host.can_transport", description=__doc__.splitlines()[0])
    parser.add_argument("--dbc", type=Path, default=DBC_PATH, help=f"DBC file to write (default {DBC_PATH})")
    parser.add_argument("--node", type=int, default=DEFAULT_NODE)
    args = parser.parse_args(argv)
    args.dbc.write_text(render_dbc(args.node))
    print(args.dbc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
