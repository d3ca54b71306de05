"""A client for a board running the kappa firmware: identity, parameters, arming, telemetry,
processor-in-the-loop steps and link counters, over any `host.transport` link.

>>> with Board.open("sim") as board:             # doctest: +SKIP
...     board.check(manifest)                     # refuses firmware built for another spec
...     board.param_set("prediction_time", 0.15)  # -> the value the board applied
...     board.arm(); rows = board.telemetry(count=50, keepalive=True); board.disarm()

Parameter names come from the generated manifest (the spec's tunables) and from
`codegen.protocol.BOARD_PARAMS` (the firmware's own); without a manifest only ids and board
parameter names work. Refusals (a save while armed, a value out of range) raise `BoardRefused`
with the board's status code; a board built for other definitions raises `BoardMismatch`.

A link that recovers: every request that expects an answer is sent again when no answer came
within `timeout / tries` seconds, up to `tries` times (`Board.retries` counts the resends per
request). A resend never applies anything twice in a way that matters: GET, HELLO, COUNTERS and
PARAM_LIST only read; SET sends the absolute value again, and a SET answered only after a
resend is read back with GET, so the value returned is the one in force; SAVE, LOAD, RESET and
DISARM leave the same state however often they run, and the firmware's ARM does nothing to a
board that is already armed (the observer and the reference are not restarted). ACK and HELLO
answers carry the request's sequence number, so an answer to any of the tries is recognised.
Two requests are never retried, since the board cannot tell a resend from a new request:
PIL_STEP (each one advances the observer) and DEBUG (each one injects a fault).

What happens on the board is reported to `event_listeners` as `BoardEvent`s: a parameter the
board applied, a reset or load of the table, arm and disarm confirmed, a DEBUG action, a boot
HELLO (the board reset), and each resend of a request. A capture records them in time order; a dashboard can show them.
"""

from __future__ import annotations

import struct
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from serial import SerialException

from kappa.codegen import paths
from kappa.codegen import manifest as manifest_module, protocol as spec
from kappa.codegen.errors import KappaError
from kappa.host.protocol import Codec, Decoder, Frame
from kappa.host.transport import Transport, TransportError, open_transport

__all__ = ["Board", "BoardError", "BoardEvent", "BoardMismatch", "BoardRefused", "BoardTimeout", "Hello",
           "ParamInfo", "TelemetryLayout", "UnknownParameter", "expected_param_hash", "load_manifest",
           "DEFAULT_MANIFEST", "DEFAULT_TRIES"]

DEFAULT_MANIFEST = paths.GENERATED_DIR / "kappa_manifest.json"
BOOT_HELLO = 0xFFFF   # HELLO.request_seq of the HELLO a board sends when it boots
DEFAULT_TRIES = 3     # sends of a request before it fails (see the module doc)
LATE_ANSWER_S = 0.05  # after a resend: how long to wait for the first try's answer to drop it
_F32_MAX = 3.4028234663852886e38
_WIRE_TYPES = {"uint8": "B", "int8": "b", "uint16": "H", "int16": "h", "uint32": "I", "int32": "i",
               "float32": "f"}


class BoardError(KappaError):
    """The board did not answer as the protocol says."""


class BoardTimeout(BoardError, TimeoutError):
    """No answer in time."""


class UnknownParameter(BoardError, LookupError):
    """A parameter name or id the board's table does not have."""


class BoardMismatch(BoardError):
    """The board runs firmware for another spec or another protocol description."""


class BoardRefused(BoardError):
    """The board answered with an error status (the status name is in `.status`)."""

    def __init__(self, message: str, status: str, value: float | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.value = value


@dataclass(frozen=True)
class BoardEvent:
    """Something the board did, as confirmed by its answer (or its boot HELLO).

    kind: "param" (name, value: the value applied), "params" (name "reset" or "load": the
    whole table), "arm", "disarm", "debug" (name: the action), "boot" (text: the reset cause),
    "retry" (name: the request sent again, text: why)."""

    kind: str
    name: str = ""
    value: float | None = None
    text: str = ""


def load_manifest(path: Path | str | None = None) -> dict:
    from kappa.codegen import manifest as manifest_module

    return manifest_module.load(Path(path) if path else DEFAULT_MANIFEST)


def local_manifests(spec_hash32: int) -> list[Path]:
    """Manifests on this machine (firmware/generated, then the builds under build/) of a spec with
    this HELLO hash: where to find the manifest for a board built here for another spec."""
    found = []
    for path in [DEFAULT_MANIFEST, *sorted(paths.build_root().glob("*/generated/kappa_manifest.json"))]:
        try:
            if manifest_module.load(path)["spec"]["hash32"] == spec_hash32:
                found.append(path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path)
        except (OSError, ValueError, KeyError):
            continue
    return found


def expected_param_hash(manifest: dict) -> int:
    """HELLO.param_hash of firmware built from this manifest and codegen.protocol."""
    entries = [(p["id"], spec.PARAM_KINDS[p["kind"]], p["min"], p["max"], p["default"])
               for p in manifest["parameters"]]
    entries += [(spec.BOARD_PARAM_BASE + i, spec.PARAM_KINDS[p.kind], p.min, p.max, p.default)
                for i, p in enumerate(spec.BOARD_PARAMS)]
    return spec.param_table_hash(entries)


def _from_f32(value: float) -> float:
    """The shortest decimal that rounds to this float32: 0.05f on the wire is 0.05 again."""
    import numpy as np

    return float(str(np.float32(value)))


_EEPROM_REASONS = {"bad_magic": "is not a kappa image", "bad_version": "was saved by firmware of another layout version",
                   "other_spec": "was saved by firmware for another spec", "bad_crc": "is corrupt (CRC mismatch)",
                   "bad_value": "holds a value the parameter table refuses"}


@dataclass(frozen=True)
class Hello:
    request_seq: int
    protocol_hash: int
    spec_hash: int
    param_hash: int
    firmware_version: int
    param_count: int
    telemetry_count: int
    telemetry_hash: int
    state: int
    eeprom: str
    reset_cause: int
    spec_name: str
    eso: str
    model_assisted: int
    velocity_gyro: int
    innovation_limit: float
    generator_version: int
    numeric: str

    @classmethod
    def from_frame(cls, f: Frame) -> "Hello":
        d = dict(f.fields)
        d["eeprom"] = spec.EEPROM_STATUS.name_of(d["eeprom"])
        d["numeric"] = spec.NUMERIC.name_of(d["numeric"])
        for key in ("spec_name", "eso"):
            d[key] = d[key].rstrip(b"\0").decode(errors="replace")
        return cls(**d)

    @property
    def options(self):
        """The ControllerOptions the board's controller was generated with."""
        from kappa.codegen.controller import ControllerOptions

        return ControllerOptions(self.eso, bool(self.model_assisted),
                                 "gyro" if self.velocity_gyro else "observer",
                                 _from_f32(self.innovation_limit) if self.innovation_limit > 0 else None)

    @property
    def at_boot(self) -> bool:
        """Sent unsolicited at boot (not an answer to HELLO_REQUEST)."""
        return self.request_seq == BOOT_HELLO

    @property
    def state_names(self) -> list[str]:
        return spec.STATE.names_of(self.state)

    @property
    def armed(self) -> bool:
        return bool(self.state & spec.STATE.value("armed"))

    @property
    def eeprom_defaults(self) -> bool:
        """The board runs the defaults because its EEPROM image was missing or invalid."""
        return bool(self.state & spec.STATE.value("eeprom_defaults"))

    @property
    def defaults_warning(self) -> str | None:
        """One line for a board that runs its defaults because the EEPROM image it found was
        corrupt or another firmware's; None for a loaded image or a blank EEPROM (a new board)."""
        if self.eeprom in ("loaded", "blank"):
            return None
        reason = _EEPROM_REASONS.get(self.eeprom) or next(
            (f"gave {c.doc}" for c in spec.EEPROM_STATUS.codes if c.name == self.eeprom), "is not valid")
        return (f"the board booted from its default parameters: the image in its EEPROM {reason} (HELLO eeprom"
                f" {self.eeprom}); `kappa param save` replaces it with the values in force")

    @property
    def generator_text(self) -> str:
        """The generator version as major.minor."""
        return f"{self.generator_version >> 8}.{self.generator_version & 0xFF}"

    @property
    def watchdog_reset(self) -> bool:
        return bool(self.reset_cause & spec.RESET_CAUSE.value("watchdog"))

    def to_json(self) -> dict:
        return {"spec_name": self.spec_name, "spec_hash": f"0x{self.spec_hash:08X}",
                "protocol_hash": f"0x{self.protocol_hash:08X}", "param_hash": f"0x{self.param_hash:04X}",
                "firmware_version": f"{self.firmware_version >> 8}.{self.firmware_version & 0xFF}",
                "options": self.options.label, "innovation_limit_rad": self.options.innovation_limit,
                "generator_version": self.generator_text, "numeric": self.numeric,
                "param_count": self.param_count, "state": self.state_names, "eeprom": self.eeprom,
                "reset_cause": spec.RESET_CAUSE.names_of(self.reset_cause)}


@dataclass(frozen=True)
class ParamInfo:
    index: int
    id: int
    name: str
    kind: str
    value: float
    min: float
    max: float
    default: float
    unit: str = ""


class TelemetryLayout:
    """Decodes TELEMETRY records by the manifest's `telemetry` field list (wire order)."""

    def __init__(self, fields: list[dict]) -> None:
        self.names = [f["name"] for f in fields]
        self.scales = [float(f.get("scale", 1.0)) for f in fields]
        self.format = "<" + "".join(_WIRE_TYPES[f["type"]] for f in fields)
        self.size = struct.calcsize(self.format)

    def decode(self, record: bytes) -> dict[str, float]:
        if len(record) != self.size:
            raise BoardError(f"telemetry record of {len(record)} bytes; the manifest describes {self.size}")
        values = struct.unpack(self.format, record)
        return {n: (v * s if s != 1.0 else v) for n, v, s in zip(self.names, values, self.scales)}


class Board:
    """Request/answer client over a Transport; telemetry is queued as it arrives.

    timeout: the longest one request waits for its answer in all [s], shared by its `tries`
    sends (see the module doc). `retries` counts the resends by request name; `event_listeners`
    get a BoardEvent for every change the board confirmed; `frame_listeners` every frame."""

    def __init__(self, transport: Transport, manifest: dict | None = None, timeout: float = 5.0,
                 tries: int = DEFAULT_TRIES) -> None:
        if tries < 1:
            raise ValueError("tries must be at least 1")
        self.transport = transport
        self.serial = transport.serial
        self.timeout = timeout
        self.tries = tries
        self.codec = Codec()
        self.decoder = Decoder("board", joined=True)   # the port may open mid-frame
        self._frames: deque[Frame] = deque()
        self.telemetry_frames: deque[Frame] = deque(maxlen=100_000)
        self.hellos: list[Frame] = []            # every HELLO seen, asked for or not (boots)
        self.frame_listeners: list[Callable[[Frame], None]] = []  # called for every frame, in order
        self.event_listeners: list[Callable[[BoardEvent], None]] = []
        self.retries: Counter[str] = Counter()   # resends by request name
        self.in_flight: str | None = None        # the request awaiting its answer, if any
        self._answer_hooks: list[tuple[str, Callable[[Frame], bool], Callable[[Frame], None]]] = []
        self._last_sent = 0.0
        self.keepalive_s = 0.05
        self.use_manifest(manifest)

    def use_manifest(self, manifest: dict | None) -> None:
        """Take parameter names and the telemetry layout from `manifest` (None: board names only)."""
        self.manifest = manifest
        self.layout = TelemetryLayout(manifest["telemetry"]) if manifest else None
        self._ids: dict[str, int] = {}
        self._names: dict[int, tuple[str, str, str]] = {}
        for p in (manifest or {}).get("parameters", []):
            self._ids[p["name"]] = p["id"]
            self._names[p["id"]] = (p["name"], p["unit"], p["kind"])
        for i, p in enumerate(spec.BOARD_PARAMS):
            self._ids[p.name] = spec.BOARD_PARAM_BASE + i
            self._names[spec.BOARD_PARAM_BASE + i] = (p.name, p.unit, p.kind)

    @classmethod
    def open(cls, url: str = "sim", manifest: dict | None = None, timeout: float = 5.0,
             tries: int = DEFAULT_TRIES, **kwargs) -> "Board":
        return cls(open_transport(url, **kwargs), manifest, timeout, tries)

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> "Board":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def retry_count(self) -> int:
        """Resends of all requests so far."""
        return sum(self.retries.values())

    @property
    def try_timeout(self) -> float:
        """How long one send of a request waits for its answer [s]."""
        return self.timeout / self.tries

    def _emit(self, event: BoardEvent) -> None:
        for listener in list(self.event_listeners):
            listener(event)

    # ------------------------------------------------------------------ link
    def send(self, name: str, **fields) -> int:
        """Send one message; returns its sequence number."""
        seq = self.codec.seq
        self.write(self.codec.encode(name, **fields))
        return seq

    def write(self, data: bytes) -> None:
        try:
            self.serial.write(data)
        except (SerialException, OSError) as exc:
            raise self._link_lost(exc) from None
        self._last_sent = time.monotonic()

    def _link_lost(self, exc: Exception) -> TransportError:
        """One line for a link that failed under us: an unplugged cable, a closed socket."""
        url = self.transport.url
        hint = (" (if that is kappa serve: it takes one client at a time; is another command connected?)"
                if url.startswith("socket://") else "")
        return TransportError(f"the link to the board ({url}) was lost: {exc}{hint}")

    def _read_available(self, timeout: float) -> bytes:
        """What has arrived, waiting up to `timeout` for the first byte."""
        try:
            self.serial.timeout = timeout
            data = self.serial.read(max(1, self.serial.in_waiting))
            if data and self.serial.in_waiting:
                data += self.serial.read(self.serial.in_waiting)
            return data
        except (SerialException, OSError) as exc:
            raise self._link_lost(exc) from None

    def pump(self, timeout: float = 0.0, keepalive: bool = False) -> int:
        """Read what has arrived (waiting up to `timeout` for the first byte); returns frames."""
        if keepalive and time.monotonic() - self._last_sent >= self.keepalive_s:
            self.send("heartbeat")
        data = self._read_available(timeout)
        if not data:
            return 0
        frames = self.decoder.feed(data)
        for f in frames:
            for listener in self.frame_listeners:
                listener(f)
            for hook in list(self._answer_hooks):   # an answer's event, in its place among the frames
                if f.name == hook[0] and hook[1](f):
                    self._answer_hooks.remove(hook)
                    hook[2](f)
            if f.name == "telemetry":
                self.telemetry_frames.append(f)
            else:
                if f.name == "hello":
                    self.hellos.append(f)
                    if f["request_seq"] == BOOT_HELLO:
                        causes = spec.RESET_CAUSE.names_of(f["reset_cause"])
                        self._emit(BoardEvent("boot", text=f"reset cause {', '.join(causes) or 'unknown'}"))
                self._frames.append(f)
        return len(frames)

    def wait(self, name: str, match: Callable[[Frame], bool] = lambda f: True,
             timeout: float | None = None, keepalive: bool = False) -> Frame:
        """The first queued or arriving frame `name` that `match`es (others stay queued)."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            for f in self._frames:
                if f.name == name and match(f):
                    self._frames.remove(f)
                    return f
            left = deadline - time.monotonic()
            if left <= 0:
                raise BoardTimeout(f"no {name.upper()} from the board within "
                                   f"{self.timeout if timeout is None else timeout:g} s")
            self.pump(min(left, 0.02), keepalive)

    def discard(self, name: str | None = None) -> None:
        """Drop queued frames (of one kind): read everything that has arrived first."""
        while self.pump(0.0):
            pass
        self._frames = deque(f for f in self._frames if name is not None and f.name != name)

    def request(self, name: str, answer: str, match: Callable[[Frame, list[int]], bool] | None = None,
                tries: int | None = None, keepalive: bool = False,
                on_answer: Callable[[Frame], None] | None = None, **fields) -> tuple[Frame, int]:
        """Send `name` and wait for its `answer`, sending again (bounded, see the module doc) when
        none came in time; `match(frame, seqs)` tells an answer to one of the sends (seqs: their
        sequence numbers). `on_answer(frame)` runs as the answer is read, before the frames after
        it reach the frame listeners (an event then has its place among them). Returns (the
        answer, how many sends it took)."""
        tries = self.tries if tries is None else tries
        match = match or (lambda f, seqs: True)
        per_try = self.timeout / tries
        seqs: list[int] = []
        outer, self.in_flight = self.in_flight, name
        hook = (answer, lambda f: match(f, seqs), on_answer or (lambda f: None))
        self._answer_hooks.append(hook)
        try:
            return self._tries(name, answer, match, tries, per_try, seqs, keepalive, fields)
        finally:
            self.in_flight = outer
            if hook in self._answer_hooks:
                self._answer_hooks.remove(hook)

    def _tries(self, name, answer, match, tries, per_try, seqs, keepalive, fields) -> tuple[Frame, int]:
        for attempt in range(1, tries + 1):
            seqs.append(self.send(name, **fields))
            try:
                frame = self.wait(answer, lambda f: match(f, seqs), timeout=per_try, keepalive=keepalive)
            except BoardTimeout:
                if attempt == tries:
                    raise BoardTimeout(f"no {answer.upper()} from the board in answer to {name.upper()}: "
                                       f"{tries} tr{'ies' if tries > 1 else 'y'} of {per_try:.3g} s each"
                                       ) from None
                self.retries[name] += 1
                self._emit(BoardEvent("retry", name, text=f"no {answer.upper()} within {per_try:.3g} s: sent again"))
                continue
            if attempt > 1:   # the first send's answer may still come: drop it, not the next request's
                self._drop_late(answer, lambda f: match(f, seqs))
            return frame, attempt
        raise AssertionError("unreachable")

    def _drop_late(self, answer: str, match: Callable[[Frame], bool]) -> None:
        end = time.monotonic() + LATE_ANSWER_S
        while time.monotonic() < end:
            self.pump(0.01)
        self._frames = deque(f for f in self._frames if not (f.name == answer and match(f)))

    def _command(self, name: str, tries: int | None = None, event: BoardEvent | None = None, **fields) -> str:
        """Send a command answered by ACK; returns the status; `event` is emitted if it is ok."""
        msg_id = spec.message(name).id
        ok = spec.STATUS.value("ok")
        ack, _ = self.request(name, "ack", lambda f, seqs: f["request_id"] == msg_id and f["request_seq"] in seqs,
                              tries=tries, on_answer=lambda f: event and f["status"] == ok and self._emit(event),
                              **fields)
        return spec.STATUS.name_of(ack["status"])

    def _checked(self, name: str, event: BoardEvent | None = None, **fields) -> None:
        status = self._command(name, event=event, **fields)
        if status != "ok":
            why = _status_doc(status)
            if status == "fault":  # say which: the latched fault bits HELLO reports
                latched = [n for n in self.hello().state_names if n.startswith("fault_")]
                why = f"{why}; fault bits set: {', '.join(latched) or 'none'}"
            raise BoardRefused(f"{name.upper()} refused by the board: {status} ({why})", status)

    # ------------------------------------------------------------------ identity
    def hello(self) -> Hello:
        """The board's HELLO. A boot HELLO counts as the answer: a UNO resets when its port opens
        (DTR), so the first request may reach the bootloader, which drops it and starts the
        firmware; the firmware's boot HELLO then says the same things as an answer would. Boot
        HELLOs already read are not answers (they stay in `boots()`): a HELLO is a round trip."""
        self._frames = deque(f for f in self._frames if not (f.name == "hello" and f["request_seq"] == BOOT_HELLO))
        frame, _ = self.request("hello_request", "hello",
                                lambda f, seqs: f["request_seq"] in seqs or f["request_seq"] == BOOT_HELLO)
        return Hello.from_frame(frame)

    def boots(self) -> list[Hello]:
        """The boot HELLOs received so far (each a reset of the board since the port opened)."""
        while self.pump(0.0):
            pass
        return [Hello.from_frame(f) for f in self.hellos if f["request_seq"] == BOOT_HELLO]

    def check(self, manifest: dict | None = None) -> Hello:
        """HELLO, then refuse a board whose firmware was built for another spec, protocol,
        parameter table, telemetry layout or generator version (the controller options are the
        PIL's to check: parameters and telemetry do not depend on them)."""
        manifest = manifest or self.manifest
        h = self.hello()
        if h.protocol_hash != spec.PROTOCOL_HASH:
            raise BoardMismatch(
                f"the board's firmware speaks protocol 0x{h.protocol_hash:08X}, this host 0x{spec.PROTOCOL_HASH:08X}:"
                " rebuild and flash it (kappa build && kappa flash --port PORT)")
        if manifest is not None:
            want = manifest["spec"]
            if h.spec_hash != want["hash32"]:
                local = local_manifests(h.spec_hash)
                hint = f"; or, to talk to the board as it is, --manifest {local[0]}" if local else ""
                raise BoardMismatch(
                    f"the board runs spec {h.spec_name!r} (hash 0x{h.spec_hash:08X}), not {want['name']!r}"
                    f" (hash 0x{want['hash32']:08X}): build and flash firmware for it"
                    f" (kappa build --spec {want['name']} && kappa flash --port PORT){hint}")
            expected = expected_param_hash(manifest)
            if h.param_hash != expected:
                raise BoardMismatch(
                    f"the board's parameter table (hash 0x{h.param_hash:04X}) differs from the manifest's"
                    f" (0x{expected:04X}) although the spec {h.spec_name!r} matches: rebuild the firmware")
            layout = manifest_module.telemetry_hash(manifest["telemetry"])
            if h.telemetry_hash != layout:
                raise BoardMismatch(
                    f"the board's telemetry layout (hash 0x{h.telemetry_hash:04X}) differs from the manifest's"
                    f" (0x{layout:04X}): its firmware comes from another generator version; rebuild it")
            version = manifest["generator"]["version"]
            if h.generator_version != manifest_module.version_code(version):
                raise BoardMismatch(
                    f"the board's controller was generated by kappa-codegen {h.generator_text}, the manifest's"
                    f" by {version}: rebuild and flash the firmware")
        return h

    # ------------------------------------------------------------------ parameters
    def param_id(self, name_or_id: str | int) -> int:
        if isinstance(name_or_id, int):
            return name_or_id
        try:
            return self._ids[name_or_id]
        except KeyError:
            raise UnknownParameter(f"no parameter {name_or_id!r}; known: {', '.join(self._ids)}") from None

    def param_name(self, pid: int) -> str:
        return self._names.get(pid, (f"param_{pid}", "", ""))[0]

    def param_unit(self, name_or_id: str | int) -> str:
        """The parameter's unit (from the manifest or codegen.protocol; "" if it has none)."""
        return self._names.get(self.param_id(name_or_id), ("", "", ""))[1]

    def param_get(self, name_or_id: str | int) -> float:
        pid = self.param_id(name_or_id)
        f, _ = self.request("param_get", "param_value", lambda f, seqs: f["id"] == pid, id=pid)
        if f["status"] != spec.STATUS.value("ok"):
            status = spec.STATUS.name_of(f["status"])
            raise BoardRefused(f"PARAM_GET {self.param_name(pid)}: {status} ({_status_doc(status)})", status)
        return f["value"]

    def param_set(self, name_or_id: str | int, value: float) -> float:
        """Set a parameter; returns the value the board applied (raises BoardRefused if kept).

        A value beyond float32 (what the board stores) is refused here, without a request."""
        pid = self.param_id(name_or_id)
        value = float(value)
        if abs(value) > _F32_MAX and abs(value) != float("inf"):
            raise BoardRefused(f"{self.param_name(pid)} = {value!r} refused: out_of_range (beyond the float32 the"
                               f" board stores, |value| <= {_F32_MAX:.6g})", "out_of_range")
        ok = spec.STATUS.value("ok")
        name = self.param_name(pid)
        f, sends = self.request("param_set", "param_value", lambda f, seqs: f["id"] == pid, id=pid, value=value,
                                on_answer=lambda f: f["status"] == ok and self._emit(BoardEvent("param", name, f["value"])))
        status = spec.STATUS.name_of(f["status"])
        if status != "ok":
            why = "" if status in ("out_of_range", "not_finite") else f", {_status_doc(status)}"
            raise BoardRefused(f"{self.param_name(pid)} = {value!r} refused: {status}{why}"
                               f" (the board keeps {f['value']:g})", status, f["value"])
        applied = f["value"]
        if sends > 1:     # the answer may be a late one of another request for this id: read it back
            applied = self.param_get(pid)
            if applied != f["value"]:
                self._emit(BoardEvent("param", name, applied))
        return applied

    def param_list(self) -> list[ParamInfo]:
        """The whole parameter table; rows lost on the link are asked for again from their index
        (PARAM_LIST start=i), at most `tries` requests in all."""
        self.discard("param_info")
        rows: dict[int, ParamInfo] = {}
        count: int | None = None
        start = 0
        for attempt in range(1, self.tries + 1):
            self.send("param_list", start=start)
            while count is None or len(rows) < count:
                try:
                    f = self.wait("param_info", timeout=self.try_timeout)
                except BoardTimeout:
                    break
                count = f["count"]
                name, unit, _ = self._names.get(f["id"], (f"param_{f['id']}", "", ""))
                kind = "int" if f["kind"] == 1 else "float"
                rows[f["index"]] = ParamInfo(f["index"], f["id"], name, kind, f["value"], f["min"], f["max"],
                                             f["default_value"], unit)
            if count is not None and len(rows) >= count:
                if attempt > 1:
                    self._drop_late("param_info", lambda f: True)
                return [rows[i] for i in sorted(rows)]
            missing = [i for i in range(count or 1) if i not in rows]
            start = missing[0]
            if attempt < self.tries:
                self.retries["param_list"] += 1
                self._emit(BoardEvent("retry", "param_list", text=f"PARAM_INFO rows from {start} on missing: asked again"))
        have = f"{len(rows)} of {count}" if count is not None else "none"
        raise BoardTimeout(f"PARAM_LIST: {have} PARAM_INFO rows from the board in {self.tries} requests of"
                           f" {self.try_timeout:.3g} s each")

    def save(self) -> None:
        self._checked("param_save")

    def load(self) -> None:
        self._checked("param_load", BoardEvent("params", "load"))

    def reset_params(self) -> None:
        self._checked("param_reset", BoardEvent("params", "reset"))

    # ------------------------------------------------------------------ running
    def arm(self) -> None:
        self._checked("arm", BoardEvent("arm"))

    def disarm(self) -> None:
        self._checked("disarm", BoardEvent("disarm"))

    def heartbeat(self) -> None:
        self.send("heartbeat")

    def reference(self, r: float, rd: float = 0.0, rdd: float = 0.0) -> None:
        self.send("reference", r=r, rd=rd, rdd=rdd)

    def debug(self, action: str) -> str:
        """A failsafe test (DEBUG_ACTIONS); sent once, never retried (each one injects a fault)."""
        return self._command("debug", tries=1, event=BoardEvent("debug", action),
                             action=spec.DEBUG_ACTIONS.value(action), magic=spec.DEBUG_MAGIC)

    def pil_step(self, y: float, gyro: float, r: float, rd: float, rdd: float, reset: bool = False) -> dict:
        """One kappa_step on the board; returns status, state, cycles, u, u_unc, kappa, xh.
        Sent once, never retried: a second PIL_STEP would advance the observer again."""
        f, _ = self.request("pil_step", "pil_result", tries=1,
                            flags=spec.PIL_FLAGS.value("reset") if reset else 0, y=y, gyro=gyro, r=r, rd=rd, rdd=rdd)
        status = spec.STATUS.name_of(f["status"])
        if status != "ok":
            raise BoardRefused(f"PIL_STEP refused: {status}", status)
        return dict(f.fields)

    def counters(self) -> dict:
        f, _ = self.request("counters_request", "counters")
        return dict(f.fields)

    def telemetry(self, count: int | None = None, duration_s: float | None = None,
                  keepalive: bool = False, timeout: float | None = None, fresh: bool = False) -> list[dict]:
        """Collect `count` telemetry records (or all within `duration_s` wall seconds), decoded by
        the manifest, oldest first: records queued since the port opened come first unless
        `fresh` drops them. keepalive sends heartbeats meanwhile (an armed board needs them)."""
        if self.layout is None:
            raise BoardError("decoding telemetry needs the manifest (Board(..., manifest=...))")
        if fresh:
            while self.pump(0.0):
                pass
            self.telemetry_frames.clear()
        rows: list[dict] = []
        start = time.monotonic()
        deadline = start + (timeout if timeout is not None else (duration_s or 0) + 10 * self.timeout)
        while True:
            while self.telemetry_frames and (count is None or len(rows) < count):
                f = self.telemetry_frames.popleft()
                row = self.layout.decode(f["record"])
                row["state"] = f["state"]
                rows.append(row)
            now = time.monotonic()
            if count is not None and len(rows) >= count:
                return rows
            if duration_s is not None and now - start >= duration_s:
                return rows
            if now > deadline:
                raise BoardTimeout(f"{len(rows)} telemetry records in {now - start:.1f} s, wanted {count}")
            self.pump(0.01, keepalive)


def _status_doc(status: str) -> str:
    """What a STATUS code means (codegen.protocol), for the one-line refusals."""
    return next((c.doc for c in spec.STATUS.codes if c.name == status), status)
