"""The serial protocol between host and board: ONE description, read by both sides.

Everything about the link lives here: frame format, message ids and field layouts, status and
flag codes, and the board's own parameters (the ones that are not spec tunables). From it

- `render_header()` writes `firmware/src/kappa_protocol.h` (templates `protocol_header.j2`),
- `render_doc()` writes `firmware/PROTOCOL.md` (template `protocol_doc.j2`),
- `host.protocol` builds its codec at import time from `MESSAGES` directly,

so message ids and layouts are never typed twice. `python -m kappa.codegen.protocol` regenerates both
files; a test fails when the committed ones differ from what this module renders.

Frame format (MAVLink-like, COBS framed)::

    wire    = COBS(body) 0x00
    body    = msg_id:u8  seq:u8  payload  crc:u16 (little-endian)
    crc     = CRC-16/XMODEM (poly 0x1021, init 0) over msg_id, seq, payload, crc_extra

`crc_extra` is one byte per message derived from its name and field layout (as MAVLink's
CRC_EXTRA): a peer built from another description rejects the frame as a bad CRC instead of
misreading it. `PROTOCOL_HASH` (in HELLO) identifies the whole description.
"""

from __future__ import annotations

import binascii
import hashlib
import json
import struct
import sys
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from kappa.codegen import paths

HEADER_PATH = paths.FIRMWARE_DIR / "src" / "kappa_protocol.h"
DOC_PATH = paths.FIRMWARE_DIR / "PROTOCOL.md"

PROTOCOL_VERSION = 1
#: Firmware version reported in HELLO (major << 8 | minor).
FIRMWARE_VERSION = 0x0100
#: Largest decoded body (id + seq + payload + crc) either side accepts.
MAX_PAYLOAD = 60
MAX_BODY = 2 + MAX_PAYLOAD + 2
#: Largest COBS-encoded body without its 0x00 delimiter.
MAX_ENCODED = MAX_BODY + (MAX_BODY + 253) // 254

#: Field types: name -> (struct format char, C type, size in bytes).
TYPES: dict[str, tuple[str, str, int]] = {
    "u8": ("B", "uint8_t", 1),
    "i8": ("b", "int8_t", 1),
    "u16": ("H", "uint16_t", 2),
    "i16": ("h", "int16_t", 2),
    "u32": ("I", "uint32_t", 4),
    "i32": ("i", "int32_t", 4),
    "f32": ("f", "float", 4),
}


@dataclass(frozen=True)
class Field:
    """One field of a message payload. `count` > 1 makes a fixed array; `variable` a trailing
    array of 0..count elements whose length follows from the frame length."""

    name: str
    type: str
    unit: str = ""
    doc: str = ""
    count: int = 1
    variable: bool = False

    @property
    def c_type(self) -> str:
        return TYPES[self.type][1]

    @property
    def size(self) -> int:
        return TYPES[self.type][2] * self.count

    @property
    def elem_size(self) -> int:
        return TYPES[self.type][2]

    @property
    def struct_format(self) -> str:
        """`struct` format; a u8 array is `bytes` (e.g. a NUL-padded name)."""
        fmt = TYPES[self.type][0]
        if self.count > 1 and self.type == "u8":
            return f"{self.count}s"
        return f"{self.count}{fmt}" if self.count > 1 else fmt

    @property
    def c_declaration(self) -> str:
        suffix = f"[{self.count}]" if self.count > 1 or self.variable else ""
        return f"{self.c_type} {self.name}{suffix};"


@dataclass(frozen=True)
class Message:
    """A message: `sender` is "host" or "board"; ids below 0x80 go host -> board."""

    name: str
    id: int
    sender: str
    doc: str
    fields: tuple[Field, ...] = ()
    reply: str = ""  # what the board answers with (host messages), for the docs

    @property
    def macro(self) -> str:
        return self.name.upper()

    @property
    def c_struct(self) -> str:
        return f"kappa_msg_{self.name}_t"

    @cached_property   # a frozen message: computed once (every frame the host codes reads it)
    def fixed_fields(self) -> tuple[Field, ...]:
        return tuple(f for f in self.fields if not f.variable)

    @cached_property
    def variable_field(self) -> Field | None:
        var = [f for f in self.fields if f.variable]
        return var[0] if var else None

    @cached_property
    def min_size(self) -> int:
        """Payload bytes without the variable trailing array (= the size, if there is none)."""
        return sum(f.size for f in self.fixed_fields)

    @cached_property
    def max_size(self) -> int:
        return sum(f.size for f in self.fields)

    @cached_property
    def struct_format(self) -> str:
        """`struct` format of the fixed part, little-endian, no padding."""
        return "<" + "".join(f.struct_format for f in self.fixed_fields)

    @cached_property
    def crc_extra(self) -> int:
        """One byte from the name and layout (MAVLink CRC_EXTRA): another layout, another seed."""
        text = self.name + " " + " ".join(
            f"{f.type} {f.name}{'[]' if f.variable else ''}{f.count if f.count > 1 else ''}"
            for f in self.fields)
        crc = binascii.crc_hqx(text.encode(), 0)
        return (crc & 0xFF) ^ (crc >> 8)


@dataclass(frozen=True)
class Code:
    """A named constant of an enumeration (status codes, flags, reasons)."""

    name: str
    value: int
    doc: str


@dataclass(frozen=True)
class Enum:
    name: str
    doc: str
    codes: tuple[Code, ...]
    flags: bool = False  # bit masks, not exclusive values

    def value(self, code: str) -> int:
        for c in self.codes:
            if c.name == code:
                return c.value
        raise KeyError(f"{self.name} has no code {code!r}")

    def name_of(self, value: int) -> str:
        for c in self.codes:
            if c.value == value:
                return c.name
        return f"{self.name}_{value}"

    def names_of(self, mask: int) -> list[str]:
        return [c.name for c in self.codes if mask & c.value]


@dataclass(frozen=True)
class BoardParam:
    """A parameter of the firmware itself (not of the spec): id BOARD_PARAM_BASE + index."""

    name: str
    default: float
    min: float
    max: float
    unit: str
    doc: str
    kind: str = "float"  # "float" or "int"
    #: when it may change (ARMED codes): "safe" armed or not, "lower_only" armed (raising it waits
    #: for DISARM), "disarmed_only"; a parameter that does not say is disarmed_only
    armed: str = "disarmed_only"


# ----------------------------------------------------------------------------- enumerations
STATUS = Enum("status", "Result of a request (PARAM_VALUE.status, ACK.status, PIL_RESULT.status).", (
    Code("ok", 0, "done"),
    Code("unknown_param", 1, "no parameter with that id (same value as KAPPA_ERR_UNKNOWN_PARAM)"),
    Code("out_of_range", 2, "value outside [min, max]"),
    Code("not_finite", 3, "value is NaN or infinite"),
    Code("armed", 4, "refused while armed (save, load, reset, PIL_STEP, and setting a parameter classed "
                     "disarmed_only: encoder, motor constants, sample_time); disarm first"),
    Code("fault", 5, "refused while a fault is latched (DISARM clears it)"),
    Code("eeprom_invalid", 6, "no valid image in EEPROM (LOAD)"),
    Code("bad_request", 7, "malformed request (wrong magic, unknown action)"),
    Code("no_gyro", 8, "ARM refused: the law uses the gyro rate, and gyro_enable is 0 or the MPU6050 "
                       "does not answer"),
    Code("position_out_of_range", 9, "ARM refused: the measured angle is outside the spec's position range"),
    Code("armed_raise", 10, "refused while armed: this limit may be lowered while armed, not raised above "
                            "the value in force; disarm first"),
    Code("not_whole", 11, "must be a whole number (an int parameter)"),
))

ARMED = Enum("armed", "When a parameter may be set (PARAM_INFO.armed; the manifest's `armed`).", (
    Code("safe", 0, "armed or disarmed (gains, references, telemetry rate), within [min, max]"),
    Code("lower_only", 1, "armed only to a value no higher than the one in force (a limit); any value "
                          "disarmed"),
    Code("disarmed_only", 2, "disarmed only (encoder direction and resolution, motor constants, the "
                             "sample time): refused while armed with STATUS_ARMED"),
))

STATE = Enum("state", "Board state bits (HELLO.state, TELEMETRY.state, PIL_RESULT.state, COUNTERS.state).", (
    Code("armed", 0x01, "the control loop drives the motor"),
    Code("fault_nan", 0x02, "a step produced NaN/Inf: torque 0, disarmed (latched)"),
    Code("fault_heartbeat", 0x04, "disarmed because the host went silent (latched)"),
    Code("fault_gyro", 0x08, "the MPU6050 did not answer; rate taken as 0 (a law that uses the rate "
                             "is disarmed, latched)"),
    Code("eeprom_defaults", 0x10, "booted with defaults: the EEPROM image was missing or invalid"),
    Code("watchdog_reset", 0x20, "the last reset was by the watchdog"),
    Code("overrun", 0x40, "a control period was missed since boot"),
    Code("fault_range", 0x80, "armed, the measured angle left the spec's position range (the premise of the "
                              "controller and of the fixed-point proof; an inverted encoder runs away so): "
                              "torque 0, disarmed (latched)"),
), flags=True)

EEPROM_STATUS = Enum("eeprom", "What the boot-time EEPROM load found (HELLO.eeprom).", (
    Code("loaded", 0, "a valid image was loaded"),
    Code("blank", 1, "erased EEPROM (no image): defaults"),
    Code("bad_magic", 2, "not a kappa image: defaults"),
    Code("bad_version", 3, "image of another layout version: defaults"),
    Code("other_spec", 4, "image saved by firmware for another spec hash: defaults"),
    Code("bad_crc", 5, "image corrupt (CRC mismatch): defaults"),
    Code("bad_value", 6, "image holds a value the parameter table refuses: defaults"),
))

RESET_CAUSE = Enum("reset", "MCUSR at boot (HELLO.reset_cause).", (
    Code("power_on", 0x01, "PORF"),
    Code("external", 0x02, "EXTRF (reset pin, e.g. avrdude's DTR pulse)"),
    Code("brown_out", 0x04, "BORF"),
    Code("watchdog", 0x08, "WDRF"),
), flags=True)

PIL_FLAGS = Enum("pil", "PIL_STEP.flags bits.", (
    Code("reset", 0x01, "initialise the observer at y (kappa_state_init) before the step"),
), flags=True)

NUMERIC = Enum("numeric", "Arithmetic of the board's generated controller (HELLO.numeric).", (
    Code("float", 0, "float32 (kappa_controller.c, the default build)"),
    Code("fixed", 1, "fixed point with a proven error bound (kappa_controller_fixed.c, make NUMERIC=fixed)"),
))

DEBUG_ACTIONS = Enum("debug", "DEBUG.action values (each needs DEBUG_MAGIC).", (
    Code("hang", 1, "disable interrupts and spin: the watchdog must reset the board"),
    Code("poison", 2, "make the next measurement NaN: exercises the NaN failsafe"),
    Code("stall", 3, "make the next control period's work DEBUG_STALL_MS longer, interrupts on: the "
                     "periods missed meanwhile are counted as overruns (exercises the overrun count)"),
))
DEBUG_MAGIC = 0xD1E5
DEBUG_STALL_MS = 5  # ms: at the default Ts = 2 ms, two missed periods

BOARD_PARAM_BASE = 0x80
PARAM_KINDS = {"float": 0, "int": 1}

#: Arm-time classes: the telemetry rate is safe, the heartbeat timeout (a limit on silence) may only
#: shorten while armed; the encoder's direction and resolution, the motor constants and the gyro
#: switch change the loop under a running motor (an inverted encoder is positive feedback) and wait
#: for DISARM (the default).
BOARD_PARAMS: tuple[BoardParam, ...] = (
    BoardParam("telemetry_decimation", 5, 0, 250, "periods",
               "control periods per TELEMETRY frame; 0 = no telemetry", "int", "safe"),
    BoardParam("heartbeat_timeout", 0.25, 0.01, 10.0, "s",
               "while armed, disarm when no valid frame arrived for this long", armed="lower_only"),
    BoardParam("encoder_ppr", 600, 1, 10000, "pulses/rev",
               "encoder pulses per revolution per channel; x4 decoding gives 4 * ppr counts", "int"),
    BoardParam("encoder_invert", 0, 0, 1, "", "1 reverses the encoder's sense", "int"),
    BoardParam("motor_torque_constant", 0.1, 0.001, 10.0, "N m/A",
               "motor torque constant Kt (= back-EMF constant in SI units)"),
    BoardParam("motor_resistance", 2.0, 0.01, 100.0, "ohm", "winding resistance R"),
    BoardParam("motor_supply_voltage", 12.0, 1.0, 48.0, "V", "H-bridge supply voltage"),
    BoardParam("motor_gear_ratio", 5.0, 0.1, 100.0, "", "arm torque / motor torque (pulleys and belt)"),
    BoardParam("motor_backemf", 1, 0, 1, "",
               "1 adds Kt * gear * velocity estimate to the voltage (back-EMF compensation)", "int"),
    BoardParam("gyro_enable", 0, 0, 1, "",
               "1 reads the MPU6050 rate over TWI every period (disarmed only: it changes what a gyro law "
               "reads and the period's work)", "int"),
)

# ----------------------------------------------------------------------------- messages
_F = Field
MESSAGES: tuple[Message, ...] = (
    # host -> board
    Message("hello_request", 0x01, "host", "Ask who the board is.", reply="HELLO"),
    Message("param_list", 0x02, "host",
            "Ask for PARAM_INFO of every parameter from index `start` on, one frame each.",
            (_F("start", "u8", doc="first table index to send"),), reply="PARAM_INFO x (count - start)"),
    Message("param_get", 0x03, "host", "Read one parameter.", (_F("id", "u8"),), reply="PARAM_VALUE"),
    Message("param_set", 0x04, "host",
            "Set one parameter; the answer carries the value actually applied, or the error and the "
            "value kept.", (_F("id", "u8"), _F("value", "f32", "param unit")), reply="PARAM_VALUE"),
    Message("param_save", 0x05, "host",
            "Write all parameters to EEPROM (magic, version, spec hash, CRC). Refused while armed.",
            reply="ACK"),
    Message("param_load", 0x06, "host", "Reload the parameters from EEPROM. Refused while armed.",
            reply="ACK"),
    Message("param_reset", 0x07, "host", "Restore the defaults (RAM only). Refused while armed.",
            reply="ACK"),
    Message("arm", 0x08, "host",
            "Start driving the motor: the observer starts at the current angle and the on-board "
            "reference at t = 0. Refused while a fault is latched.", reply="ACK"),
    Message("disarm", 0x09, "host", "Stop driving (torque 0) and clear latched faults.", reply="ACK"),
    Message("heartbeat", 0x0A, "host",
            "Keeps an armed board armed (any valid frame does). No answer."),
    Message("reference", 0x0B, "host",
            "Streamed reference (reference_mode 3), held until the next one. No answer.",
            (_F("r", "f32", "rad"), _F("rd", "f32", "rad/s"), _F("rdd", "f32", "rad/s^2"))),
    Message("pil_step", 0x0C, "host",
            "Processor in the loop: run one kappa_step on these measurements (disarmed only).",
            (_F("flags", "u8", doc="PIL_RESET: initialise the observer at y first"),
             _F("y", "f32", "rad"), _F("gyro", "f32", "rad/s"),
             _F("r", "f32", "rad"), _F("rd", "f32", "rad/s"), _F("rdd", "f32", "rad/s^2")),
            reply="PIL_RESULT"),
    Message("counters_request", 0x0D, "host", "Ask for the link and loop counters.", reply="COUNTERS"),
    Message("debug", 0x0E, "host", "Failsafe tests (DEBUG_*); needs the magic word.",
            (_F("action", "u8"), _F("magic", "u16", doc="must be DEBUG_MAGIC")), reply="ACK"),
    # board -> host
    Message("hello", 0x81, "board", "Identity and boot state; also sent unsolicited at every boot.", (
        _F("request_seq", "u16", doc="seq of the HELLO_REQUEST answered; 0xFFFF: sent at boot"),
        _F("protocol_hash", "u32", doc="PROTOCOL_HASH of the description the firmware was built from"),
        _F("spec_hash", "u32", doc="KAPPA_SPEC_HASH: first 32 bits of the spec's SHA-256"),
        _F("param_hash", "u16", doc="CRC-16 of the parameter table (ids, kinds, min, max, defaults)"),
        _F("firmware_version", "u16", doc="major << 8 | minor"),
        _F("param_count", "u8", doc="entries in the parameter table"),
        _F("telemetry_count", "u8", doc="fields in the TELEMETRY record"),
        _F("telemetry_hash", "u16", doc="KAPPA_TELEMETRY_HASH: CRC-16 of the record's layout, units and scales"),
        _F("state", "u8", doc="STATE_* bits"),
        _F("eeprom", "u8", doc="EEPROM_* result of the boot-time load"),
        _F("reset_cause", "u8", doc="RESET_* bits (MCUSR at boot)"),
        _F("spec_name", "u8", doc="the spec's name, NUL padded", count=16),
        _F("eso", "u8", doc="ESO discretisation the controller was generated with, NUL padded", count=8),
        _F("model_assisted", "u8", doc="1: generated with the nominal model in the law"),
        _F("velocity_gyro", "u8", doc="1: generated to use the gyro rate in the law"),
        _F("innovation_limit", "f32", doc="clamp of the ESO innovation the controller was generated with [rad]; 0: none"),
        _F("generator_version", "u16", doc="kappa-codegen version of the generated controller, major << 8 | minor"),
        _F("numeric", "u8", doc="NUMERIC_*: float32 or fixed-point controller"),
    )),
    Message("param_info", 0x82, "board", "One entry of the parameter table.", (
        _F("index", "u8"), _F("count", "u8", doc="entries in the table"),
        _F("id", "u8", doc="spec tunables 0.., board parameters BOARD_PARAM_BASE.."),
        _F("kind", "u8", doc="0 float, 1 int (whole numbers only)"),
        _F("armed", "u8", doc="ARMED_*: whether it may be set while armed"),
        _F("value", "f32"), _F("min", "f32"), _F("max", "f32"), _F("default_value", "f32"),
    )),
    Message("param_value", 0x83, "board", "A parameter's value after GET or SET.", (
        _F("id", "u8"), _F("status", "u8", doc="STATUS_*"),
        _F("value", "f32", doc="the value in force (applied, or kept on error)"),
    )),
    Message("ack", 0x84, "board", "Answer to a command.", (
        _F("request_id", "u8", doc="msg id of the request"),
        _F("request_seq", "u8", doc="seq of the request"),
        _F("status", "u8", doc="STATUS_*"),
    )),
    Message("pil_result", 0x85, "board", "Answer to PIL_STEP: the step's outputs.", (
        _F("status", "u8", doc="STATUS_*"), _F("state", "u8", doc="STATE_* bits"),
        _F("cycles", "u16", "cycles", "CPU cycles of kappa_step on the board"),
        _F("u", "f32", "N m", "clamped torque (0 on a NaN fault)"),
        _F("u_unc", "f32", "N m", "unconstrained torque of eq. 12"),
        _F("kappa", "f32", "", "reduction factor of eq. 22"),
        _F("xh", "f32", doc="ESO estimate used by the law", count=3),
    )),
    Message("telemetry", 0x86, "board",
            "Every telemetry_decimation control periods: the board state, then one telemetry record "
            "laid out as the manifest's `telemetry` fields (wire order, little-endian).", (
        _F("state", "u8", doc="STATE_* bits"),
        _F("record", "u8", count=MAX_PAYLOAD - 1, variable=True,
           doc="the manifest's telemetry fields, packed in order"),
    )),
    Message("counters", 0x87, "board", "Link and loop counters since boot (wrap at 2^16).", (
        _F("rx_frames", "u16", doc="valid frames received"),
        _F("rx_bad_cobs", "u16", doc="frames whose COBS encoding is broken"),
        _F("rx_too_short", "u16", doc="frames shorter than id + seq + crc"),
        _F("rx_too_long", "u16", doc="frames longer than the receive buffer"),
        _F("rx_unknown", "u16", doc="frames with an unknown message id"),
        _F("rx_bad_crc", "u16", doc="frames whose CRC does not match"),
        _F("rx_bad_length", "u16", doc="valid CRC, payload size wrong for the id"),
        _F("rx_seq_gaps", "u16", doc="host frames missing by sequence number"),
        _F("uart_errors", "u16", doc="UART overrun or framing errors"),
        _F("tx_dropped", "u16", doc="TELEMETRY frames not sent because the transmit buffer was full"),
        _F("tx_replies_dropped", "u16",
           doc="answers to requests not sent because the transmit buffer was full (one per answer; a "
               "PARAM_LIST restarted by the next one counts the PARAM_INFO it had not sent yet)"),
        _F("overruns", "u16", doc="missed control periods"),
        _F("cycles_max", "u16", "cycles", "longest kappa_step since boot"),
        _F("period_cycles_max", "u16", "cycles",
           "longest control period's work since boot: the whole tick, nested interrupts included "
           "(a period at 1 kHz has 16000); 65535: a tick outlasted its period (an overrun), beyond what "
           "the cycle stamps measure exactly"),
        _F("uptime_ms", "u32", "ms", "control periods since boot times the period"),
        _F("state", "u8", doc="STATE_* bits"),
        _F("saturated_periods", "u16", "periods",
           "armed control periods in which the motor limited the torque (TELEMETRY duty_saturated)"),
    )),
)

ENUMS = (STATUS, STATE, EEPROM_STATUS, RESET_CAUSE, PIL_FLAGS, NUMERIC, DEBUG_ACTIONS, ARMED)
BAD_FRAME_COUNTERS = ("rx_bad_cobs", "rx_too_short", "rx_too_long", "rx_unknown", "rx_bad_crc",
                      "rx_bad_length")


def message(name: str) -> Message:
    for m in MESSAGES:
        if m.name == name:
            return m
    raise KeyError(f"no message {name!r}")


def message_by_id(msg_id: int) -> Message | None:
    for m in MESSAGES:
        if m.id == msg_id:
            return m
    return None


def _check() -> None:
    ids = [m.id for m in MESSAGES]
    names = [m.name for m in MESSAGES]
    assert len(set(ids)) == len(ids), "message ids repeat"
    assert len(set(names)) == len(names), "message names repeat"
    for m in MESSAGES:
        assert (m.id < 0x80) == (m.sender == "host"), f"{m.name}: id range does not match sender"
        assert m.max_size <= MAX_PAYLOAD, f"{m.name}: payload {m.max_size} > MAX_PAYLOAD"
        var = [f for f in m.fields if f.variable]
        assert len(var) <= 1 and (not var or m.fields[-1].variable), f"{m.name}: variable field"
        for f in m.fields:
            assert f.type in TYPES, f"{m.name}.{f.name}: type {f.type}"
    for p in BOARD_PARAMS:
        assert p.min <= p.default <= p.max and p.kind in PARAM_KINDS, p.name
        ARMED.value(p.armed)


_check()


def canonical() -> dict:
    """The description as plain data: the input of PROTOCOL_HASH."""
    return {
        "version": PROTOCOL_VERSION,
        "max_payload": MAX_PAYLOAD,
        "messages": [[m.name, m.id, m.sender,
                      [[f.name, f.type, f.count, f.variable] for f in m.fields]] for m in MESSAGES],
        "enums": [[e.name, [[c.name, c.value] for c in e.codes]] for e in ENUMS],
        "board_params": [[p.name, p.kind, repr(float(p.default)), repr(float(p.min)),
                          repr(float(p.max)), p.unit, p.armed] for p in BOARD_PARAMS],
        "board_param_base": BOARD_PARAM_BASE,
        "debug_magic": DEBUG_MAGIC,
        "debug_stall_ms": DEBUG_STALL_MS,
    }


PROTOCOL_HASH = int(hashlib.sha256(
    json.dumps(canonical(), sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:8], 16)


def param_table_hash(entries: list[tuple[int, int, float, float, float]]) -> int:
    """CRC-16/XMODEM over (id:u8, kind:u8, min:f32, max:f32, default:f32) little-endian per entry,
    in table order: what the firmware computes at boot for HELLO.param_hash."""
    blob = b"".join(struct.pack("<BBfff", i, k, lo, hi, d) for i, k, lo, hi, d in entries)
    return binascii.crc_hqx(blob, 0)


# ----------------------------------------------------------------------------- rendering
def _c_float(x: float) -> str:
    text = repr(float(x))
    if "e" not in text and "." not in text:
        text += ".0"
    return text + "f"


def _environment():
    from kappa.codegen import templating

    return templating.environment()


def _context() -> dict:
    params = [{"macro": p.name.upper(), "id": BOARD_PARAM_BASE + i, "kind": PARAM_KINDS[p.kind],
               "armed": f"KAPPA_ARMED_{p.armed.upper()}", "armed_name": p.armed,
               "default": _c_float(p.default), "min": _c_float(p.min), "max": _c_float(p.max),
               "unit": p.unit, "doc": p.doc, "name": p.name, "kind_name": p.kind,
               "default_text": f"{p.default:g}", "min_text": f"{p.min:g}", "max_text": f"{p.max:g}"}
              for i, p in enumerate(BOARD_PARAMS)]
    enums = [{"prefix": e.name.upper(), "doc": e.doc, "flags": e.flags,
              "codes": [{"macro": f"KAPPA_{e.name.upper()}_{c.name.upper()}",
                         "value": f"0x{c.value:02X}" if e.flags else str(c.value),
                         "name": c.name, "doc": c.doc} for c in e.codes]} for e in ENUMS]
    messages = []
    for m in MESSAGES:
        offset, fields = 0, []
        for f in m.fields:
            note = " ".join(x for x in (f"[{f.unit}]" if f.unit else "", f.doc) if x)
            fields.append({"decl": f.c_declaration, "comment": f"   /* {note} */" if note else "",
                           "name": f.name, "type": f.type,
                           "count": f.count, "variable": f.variable, "unit": f.unit, "doc": f.doc,
                           "offset": offset, "size": f.size})
            offset += f.size
        messages.append({"name": m.name, "macro": m.macro, "id": f"0x{m.id:02X}", "sender": m.sender,
                         "doc": m.doc, "reply": m.reply, "struct": m.c_struct, "fields": fields,
                         "min_size": m.min_size, "max_size": m.max_size,
                         "crc_extra": f"0x{m.crc_extra:02X}",
                         "variable": m.variable_field.name if m.variable_field else "",
                         "variable_elem": m.variable_field.elem_size if m.variable_field else 0})
    return {
        "source": "codegen/protocol.py",
        "protocol_hash": f"0x{PROTOCOL_HASH:08X}UL",
        "protocol_hash_text": f"0x{PROTOCOL_HASH:08X}",
        "protocol_version": PROTOCOL_VERSION,
        "firmware_version": f"0x{FIRMWARE_VERSION:04X}",
        "max_payload": MAX_PAYLOAD, "max_body": MAX_BODY, "max_encoded": MAX_ENCODED,
        "board_param_base": f"0x{BOARD_PARAM_BASE:02X}", "board_param_count": len(BOARD_PARAMS),
        "debug_magic": f"0x{DEBUG_MAGIC:04X}", "debug_stall_ms": DEBUG_STALL_MS,
        "messages": messages, "enums": enums, "params": params,
        "bad_counters": BAD_FRAME_COUNTERS,
    }


def render_header() -> str:
    return _environment().get_template("protocol_header.j2").render(**_context())


def render_doc() -> str:
    return _environment().get_template("protocol_doc.j2").render(**_context())


def write(header: Path = HEADER_PATH, doc: Path = DOC_PATH) -> list[Path]:
    """Write the C header and the Markdown description; return the paths written."""
    written = []
    for path, text in ((header, render_header()), (doc, render_doc())):
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write():
        print(p, file=sys.stderr)
