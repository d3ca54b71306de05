"""The host side of the kappa serial protocol: frame codec, stream decoder, counters.

Every id, layout and CRC_EXTRA comes from `codegen.protocol` (the one description the firmware
header is generated from); nothing about a message is written down here. COBS is the `cobs`
package from PyPI, the CRC is `binascii.crc_hqx` (CRC-16/XMODEM, as avr-libc's
`_crc_xmodem_update` on the board).

>>> codec = Codec()
>>> wire = codec.encode("param_get", id=3)
>>> Decoder(accept="host").feed(wire)[0].fields
{'id': 3}
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field

from cobs import cobs

from kappa.codegen import protocol as spec
from kappa.codegen.errors import KappaError

__all__ = ["Codec", "Decoder", "Frame", "ProtocolError", "decode_payload", "encode_payload",
           "classify_body", "status_reason", "BAD_FRAME_COUNTERS"]

#: Counter names of the frames a decoder rejects (the same as the board's COUNTERS fields).
BAD_FRAME_COUNTERS = tuple(name.removeprefix("rx_") for name in spec.BAD_FRAME_COUNTERS)


def status_reason(status: int | str) -> str:
    """Why the board answered with this STATUS code (its value or its name), in words for one line
    to the user: "must be a whole number (an int parameter)" for not_whole."""
    name = spec.STATUS.name_of(status) if isinstance(status, int) else status
    for code in spec.STATUS.codes:
        if code.name == name:
            return code.doc
    return f"status {name}"


class ProtocolError(KappaError):
    """A message that cannot be encoded, or an answer that is not the one expected."""


@dataclass(frozen=True)
class Frame:
    """One valid frame: message name and id, sender's sequence number, decoded fields."""

    name: str
    id: int
    seq: int
    fields: dict
    payload: bytes = field(repr=False, default=b"")

    def __getitem__(self, key: str):
        return self.fields[key]


def encode_payload(msg: spec.Message, fields: dict) -> bytes:
    """Pack `fields` (name -> value) into the payload of `msg`; arrays as sequences or bytes."""
    missing = [f.name for f in msg.fields if f.name not in fields and not f.variable]
    unknown = sorted(set(fields) - {f.name for f in msg.fields})
    if missing or unknown:
        raise ProtocolError(f"{msg.name}: missing fields {missing}, unknown fields {unknown}")
    values = []
    for f in msg.fixed_fields:
        v = fields[f.name]
        if f.count > 1 and f.type != "u8":
            values.extend(v)
        elif f.count > 1:
            values.append(v.encode() if isinstance(v, str) else bytes(v))
        else:
            values.append(v)
    try:
        payload = struct.pack(msg.struct_format, *values)
    except struct.error as exc:
        raise ProtocolError(f"{msg.name}: {exc}") from None
    var = msg.variable_field
    if var is not None and var.name in fields:
        data = fields[var.name]
        tail = bytes(data) if var.type == "u8" else struct.pack(f"<{len(data)}{spec.TYPES[var.type][0]}", *data)
        if len(tail) > var.size:
            raise ProtocolError(f"{msg.name}.{var.name}: {len(tail)} bytes > {var.size}")
        payload += tail
    return payload


def decode_payload(msg: spec.Message, payload: bytes) -> dict:
    """Unpack a payload of `msg` (length already checked) into name -> value."""
    values = iter(struct.unpack_from(msg.struct_format, payload))
    out: dict = {}
    for f in msg.fixed_fields:
        if f.count > 1 and f.type != "u8":
            out[f.name] = [next(values) for _ in range(f.count)]
        else:
            out[f.name] = next(values)
    var = msg.variable_field
    if var is not None:
        tail = payload[msg.min_size:]
        if var.type == "u8":
            out[var.name] = bytes(tail)
        else:
            n = len(tail) // var.elem_size
            out[var.name] = list(struct.unpack_from(f"<{n}{spec.TYPES[var.type][0]}", tail))
    return out


def _crc(body_without_crc: bytes, crc_extra: int) -> int:
    return binascii.crc_hqx(bytes([crc_extra]), binascii.crc_hqx(body_without_crc, 0))


class Codec:
    """Builds wire frames, numbering them 0, 1, ..., 255, 0, ... like the board does."""

    def __init__(self) -> None:
        self.seq = 0

    def encode(self, name: str, **fields) -> bytes:
        msg = spec.message(name)
        payload = encode_payload(msg, fields)
        wire = self.encode_raw(msg.id, self.seq, payload, msg.crc_extra)
        self.seq = (self.seq + 1) & 0xFF
        return wire

    @staticmethod
    def encode_raw(msg_id: int, seq: int, payload: bytes, crc_extra: int) -> bytes:
        """COBS(id seq payload crc) 0x00 with an explicit CRC_EXTRA (tests use wrong ones)."""
        head = bytes([msg_id & 0xFF, seq & 0xFF]) + payload
        body = head + struct.pack("<H", _crc(head, crc_extra))
        return cobs.encode(body) + b"\x00"


def classify_body(encoded: bytes, accept: str = "host") -> tuple[str, Frame | None]:
    """What a receiver that accepts `accept`'s messages makes of one frame (without the 0x00):
    ("ok", frame), or (counter name, None) with the counter the board increments."""
    if len(encoded) > spec.MAX_ENCODED:
        return "too_long", None
    try:
        body = cobs.decode(encoded)
    except cobs.DecodeError:
        return "bad_cobs", None
    if len(body) < 4:
        return "too_short", None
    msg = spec.message_by_id(body[0])
    if msg is None or msg.sender != accept:
        return "unknown", None
    if _crc(body[:-2], msg.crc_extra) != struct.unpack_from("<H", body, len(body) - 2)[0]:
        return "bad_crc", None
    payload = body[2:-2]
    if not msg.min_size <= len(payload) <= msg.max_size:
        return "bad_length", None
    return "ok", Frame(msg.name, msg.id, body[1], decode_payload(msg, payload), payload)


class Decoder:
    """Splits a byte stream at 0x00 and decodes each frame; counts what it rejects.

    accept: "board" for a host reading the board (the default), "host" to read host frames.
    joined: the stream is joined midway (a port just opened): the bytes before the first 0x00 may
    be the tail of a frame, so if they are not a valid frame they are dropped without counting.
    `counters` holds frames, the BAD_FRAME_COUNTERS names and seq_gaps (sender's numbering).
    """

    def __init__(self, accept: str = "board", joined: bool = False) -> None:
        self.accept = accept
        self._joined = joined
        self._buf = bytearray()
        self._next_seq: int | None = None
        self._overflow = False
        self.counters = {"frames": 0, **{name: 0 for name in BAD_FRAME_COUNTERS}, "seq_gaps": 0}

    def feed(self, data: bytes) -> list[Frame]:
        frames = []
        self._buf += data
        while True:
            end = self._buf.find(0)
            if end < 0:
                if len(self._buf) > spec.MAX_ENCODED:   # as the board: drop, count at the 0x00
                    self._overflow = True
                    self._buf.clear()
                break
            encoded = bytes(self._buf[:end])
            del self._buf[:end + 1]
            if self._joined:
                self._joined = False
                if self._overflow or classify_body(encoded, self.accept)[0] != "ok":
                    self._overflow = False
                    continue
            if self._overflow:
                self._overflow = False
                self.counters["too_long"] += 1
                continue
            if not encoded:
                continue
            verdict, frame = classify_body(encoded, self.accept)
            if frame is None:
                self.counters[verdict] += 1
                continue
            if self._next_seq is not None and frame.seq != self._next_seq:
                self.counters["seq_gaps"] += (frame.seq - self._next_seq) & 0xFF
            self._next_seq = (frame.seq + 1) & 0xFF
            self.counters["frames"] += 1
            frames.append(frame)
        return frames

    @property
    def bad_frames(self) -> int:
        return sum(self.counters[name] for name in BAD_FRAME_COUNTERS)
