"""Capture the board's telemetry stream into a file, with a live view of the latest values.

Every frame the board sends carries the board's sequence number (one counter for all message
kinds), so lost frames are counted exactly from the gaps, whatever kind was lost. The file is
written as frames arrive (host.telemetry_log): a capture that is interrupted or killed still
leaves a readable file.

Nothing the board does during a capture goes unrecorded: the state bits of every frame are in
the file, and so are the events, in time order with the frames:

- reboot: the board reset (its boot HELLO arrived, its clock t_ms or COUNTERS' uptime went
  back, its watchdog bit appeared, or it lost its armed bit without a fault): it is disarmed and
  runs its saved parameters; the capture names it and, like a fault, exits with status 3;
- fault: a fault bit was raised (FaultLog), the board disarmed itself;
- param / params: a parameter the board applied during the capture (a scheduled `set`, or any
  `Board.param_set` meanwhile), or the whole table reset or reloaded;
- arm, disarm: confirmed by the board's ACK (name "host"), or the armed bit lost to a fault
  (name: the fault);
- debug: a DEBUG action sent (a failsafe test);
- retry: a request sent again because its answer was lost (Board's retries);
- note: a scheduled action the board refused, or parameters that could not be read back.

COUNTERS is asked for once a second (without waiting for it): its uptime tells a reboot even
when telemetry is off, and its counts end up in the summary.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from kappa.codegen import protocol as proto
from kappa.host.board import BOOT_HELLO, Board, BoardError, BoardEvent
from kappa.host.protocol import Frame
from kappa.host.telemetry_log import CaptureWriter

LIVE_REFRESH_HZ = 4.0
DRAIN_S = 0.1  # after the capture: read what was already in flight, at most this long (a stream never ends)
COUNTERS_EVERY_S = 1.0
ARMED = proto.STATE.value("armed")
WATCHDOG = proto.STATE.value("watchdog_reset")


def capture_metadata(board: Board, hello) -> dict[str, str]:
    """Spec, firmware, units, limits and parameter values (with units and defaults) at the start
    of the capture, for the file: what `kappa telemetry plot` needs besides the frames."""
    meta = {f"board.{k}": str(v) for k, v in hello.to_json().items()}
    for p in board.param_list():
        meta[f"param.{p.name}"] = repr(p.value)
        meta[f"param_unit.{p.name}"] = p.unit
        meta[f"param_default.{p.name}"] = repr(p.default)
        meta[f"param_range.{p.name}"] = f"{p.min!r} {p.max!r}"
    manifest = board.manifest or {}
    if manifest:
        meta["manifest.spec_hash"] = manifest["spec"]["hash"]
        meta["manifest.spec_name"] = manifest["spec"]["name"]
        for quantity, unit in manifest.get("units", {}).items():
            meta[f"manifest.unit.{quantity}"] = unit
        bounds = manifest.get("input_bounds")
        if bounds:
            meta["manifest.input_bounds"] = f"{bounds['min']!r} {bounds['max']!r}"
        for quantity, r in manifest.get("ranges", {}).items():
            meta[f"manifest.range.{quantity}"] = f"{r['min']!r} {r['max']!r}"
        for f in manifest.get("telemetry", []):
            meta[f"field.{f['name']}.doc"] = f.get("doc", "")
    return meta


class FaultLog:
    """The fault bits telemetry frames raise during a capture, each with the board time of the
    first frame that shows it: a capture that armed the board says when and why it disarmed."""

    FAULTS = tuple(c for c in proto.STATE.codes if c.name.startswith("fault_"))

    def __init__(self) -> None:
        self.raised: dict[str, int] = {}   # fault name -> t_ms of the first frame with it
        self._before: int | None = None    # the fault bits of the first frame

    def see(self, state: int, t_ms: float) -> list[str]:
        """Record a frame's state; returns the faults it raises first."""
        if self._before is None:
            self._before = state
        new = []
        for c in self.FAULTS:
            if state & c.value and not self._before & c.value and c.name not in self.raised:
                self.raised[c.name] = int(t_ms)
                new.append(c.name)
        return new

    def rebooted(self) -> None:
        """After a reset the fault bits start again from none."""
        self._before = 0

    def summary(self) -> str:
        """'fault_range@1234ms ...' in the order raised, or 'none'."""
        return " ".join(f"{n}@{t}ms" for n, t in self.raised.items()) or "none"

    @staticmethod
    def items(summary: str) -> list[tuple[str, int]]:
        """(fault name, t_ms) of a summary string, in the order raised."""
        pairs = (item.removesuffix("ms").split("@") for item in str(summary).split() if item != "none")
        return [(name, int(t_ms)) for name, t_ms in pairs]

    @staticmethod
    def describe(name: str, t_ms: int) -> str:
        docs = {c.name: c.doc for c in FaultLog.FAULTS}
        return f"{name} at t = {t_ms / 1000:.3f} s (board time): {docs.get(name, '?')}"

    @classmethod
    def parse(cls, summary: str) -> list[str]:
        """A summary's faults, one line each: name, board time and what the fault means."""
        return [cls.describe(name, t_ms) for name, t_ms in cls.items(summary)]


class OverrunCount:
    """Control periods the board missed during a capture: how far the telemetry's `overruns`
    counter (u16, since boot, wrapping) moved from the first frame to the last (summed over the
    boots, if the board reset meanwhile). A missed period means the loop ran slower than the Ts
    its ESO and gains were computed for."""

    FIELD = "overruns"

    def __init__(self) -> None:
        self.first: int | None = None
        self.last: int | None = None
        self._earlier = 0       # periods missed in boots before the present one

    def see(self, values: dict[str, float]) -> None:
        if self.FIELD in values:
            self.last = int(values[self.FIELD])
            if self.first is None:
                self.first = self.last

    def rebooted(self) -> None:
        if self.first is not None and self.last is not None:
            self._earlier += self.missed(self.first, self.last)
        self.first, self.last = 0, None     # the counter starts again at 0 at boot

    @staticmethod
    def missed(first: int, last: int) -> int:
        """Periods missed between two readings of the counter (one wrap at most apart)."""
        return (int(last) - int(first)) & 0xFFFF

    @property
    def count(self) -> int | None:
        """None: the telemetry has no overrun counter (or no frame arrived)."""
        if self.first is None or self.last is None:
            return self._earlier or None
        return self._earlier + self.missed(self.first, self.last)

    def summary(self) -> int | None:
        return self.count

    @staticmethod
    def warning(summary: dict) -> str | None:
        """The line to print for a summary whose capture missed periods, else None."""
        n = summary.get("overruns")
        if n in (None, "n/a", 0, "0"):
            return None
        n = int(n)
        return (f"the board missed {n} control period{'s' if n != 1 else ''} during the capture: a period's "
                "work outlasted Ts, so the loop ran slower than the ESO and gains assume (a longer "
                "sample_time, or `kappa bench` for the step's cycles)")


class SaturationCount:
    """Armed telemetry records whose `duty_saturated` is set: the motor could not deliver what the
    law would have asked (its achievable torque was the active bound of eq. 21, or the duty was
    clipped). The fraction is of the armed records (one every telemetry_decimation periods)."""

    FIELD = "duty_saturated"

    def __init__(self) -> None:
        self.armed = 0
        self.saturated = 0

    def see(self, values: dict[str, float], state: int) -> None:
        if self.FIELD in values and state & ARMED:
            self.armed += 1
            self.saturated += int(values[self.FIELD] != 0)

    def summary(self) -> float | None:
        """The saturated fraction of the armed records; None without the field or an armed record."""
        return round(self.saturated / self.armed, 4) if self.armed else None

    @staticmethod
    def warning(summary: dict) -> str | None:
        fraction = summary.get("duty_saturated_fraction")
        if not isinstance(fraction, (int, float)) or not fraction > 0:
            return None
        return (f"the motor limited the torque in {100 * fraction:.1f} % of the armed periods recorded (duty_saturated):"
                " at those speeds and that supply it cannot deliver what the law asks, and kappa shows the"
                " reduction (a stronger motor or supply, motor_* parameters that match the hardware, or a"
                " longer prediction_time)")


@dataclass(frozen=True)
class Scheduled:
    """An action at `at_s` seconds into the capture: ("set", parameter, value) or ("debug", action)."""

    at_s: float
    kind: str
    name: str
    value: float | None = None

    def describe(self) -> str:
        return f"{self.name} = {self.value:g}" if self.kind == "set" else f"DEBUG {self.name}"


class BoardWatch:
    """Tells, frame by frame, what the board did: reboots, faults, the armed bit; writes each
    as an event (see the module doc) and keeps the lines the capture reports."""

    def __init__(self, writer: CaptureWriter, clock: Callable[[], float],
                 in_flight: Callable[[], str | None] = lambda: None) -> None:
        self.writer, self.clock, self.in_flight = writer, clock, in_flight
        self.faults = FaultLog()
        self.overruns = OverrunCount()
        self.saturation = SaturationCount()
        self.reboots: list[dict] = []
        self.state: int | None = None
        self.t_ms: float | None = None
        self.expect_armed = False         # the host armed it and has not disarmed it since
        self._saw_armed = False
        self.uptime_ms: int | None = None
        self.counters: dict | None = None
        self.params: dict[str, float] = {}   # the values in force, as far as the capture knows
        self.needs_params = False            # after a reboot, reset or load: read the table again
        self.reread_why = ""

    def record(self, kind: str, name: str = "", value: float | None = None, text: str = "",
               seq: int | None = None) -> None:
        self.writer.event(self.clock(), kind, name, value, text, seq, self.state, self.t_ms)

    def reboot(self, why: str, seq: int | None = None, cause: str = "") -> None:
        entry = {"t_host_s": round(self.clock(), 6), "t_ms_before": self.t_ms, "why": why, "reset_cause": cause}
        self.reboots.append(entry)
        self.record("reboot", cause or "unknown", None, why, seq)
        self.state = self.t_ms = None
        self.uptime_ms = None
        self.expect_armed = self._saw_armed = False
        self.faults.rebooted()
        self.overruns.rebooted()
        self.needs_params, self.reread_why = True, "read back after the reboot"

    def telemetry(self, f: Frame, values: dict[str, float]) -> None:
        state = f["state"]
        t_ms = values.get("t_ms")
        if t_ms is not None and self.t_ms is not None and t_ms < self.t_ms:
            self.reboot(f"its clock went back from t_ms {self.t_ms:.0f} to {t_ms:.0f}", f.seq)
        elif self.state is not None and state & WATCHDOG and not self.state & WATCHDOG:
            self.reboot("its state gained the watchdog-reset bit", f.seq, "watchdog")
        was = self.state
        self.state = state
        if t_ms is not None:
            self.t_ms = t_ms
        for name in self.faults.see(state, t_ms or 0.0):
            self.record("fault", name, None, FaultLog.describe(name, int(t_ms or 0)), f.seq)
            if self.expect_armed and not state & ARMED:
                self.record("disarm", name, None, f"disarmed by the board: {name}", f.seq)
                self.expect_armed = False
        if state & ARMED:
            self._saw_armed = True
        elif (self.expect_armed and self._saw_armed and was is not None and was & ARMED
              and self.in_flight() != "disarm"):
            self.reboot("it lost its armed bit without a fault", f.seq)   # only a reset disarms so
        self.overruns.see(values)
        self.saturation.see(values, state)

    def board_event(self, e: BoardEvent) -> None:
        if e.kind == "boot":
            self.reboot("it sent its boot HELLO", cause=e.text.removeprefix("reset cause "))
        elif e.kind == "param":
            self.params[e.name] = e.value
            self.record("param", e.name, e.value, f"{e.name} = {e.value:g}")
        elif e.kind == "params":
            self.record("params", e.name, None, f"parameters {e.name}")
            self.needs_params, self.reread_why = True, f"read back after the {e.name}"
        elif e.kind in ("arm", "disarm"):
            self.expect_armed = e.kind == "arm"
            self.record(e.kind, "host", None, f"{e.kind}ed by the host")
        elif e.kind == "debug":
            self.record("debug", e.name, None, f"DEBUG {e.name}")
        elif e.kind == "retry":
            self.record("retry", e.name, None, e.text)

    def table(self, rows, why: str) -> None:
        """The parameter table read again: each value that differs from the one known is an event."""
        self.needs_params = False
        for r in rows:
            if r.name in self.params and self.params[r.name] != r.value:
                self.record("param", r.name, r.value, f"{r.name} = {r.value:g} ({why})")
            self.params[r.name] = r.value

    def counters_frame(self, f: Frame) -> None:
        uptime = f.fields.get("uptime_ms")
        if uptime is not None and self.uptime_ms is not None and uptime < self.uptime_ms:
            self.reboot(f"its uptime went back from {self.uptime_ms} ms to {uptime} ms", f.seq)
        self.uptime_ms = uptime
        self.counters = dict(f.fields)


def reboot_line(r: dict) -> str:
    """One line for a reboot the capture saw."""
    cause = f"; reset cause {r['reset_cause']}" if r.get("reset_cause") else ""
    return (f"the board rebooted {r['t_host_s']:.3f} s into the capture ({r['why']}{cause}): it is disarmed and"
            " runs the parameters saved in its EEPROM; anything set and not saved is lost")


def capture(board: Board, path: Path, duration_s: float | None, metadata: dict[str, str], arm: bool = False,
            live: bool = False, until: Callable[[], bool] | None = None,
            schedule: list[Scheduled] | tuple = ()) -> dict:
    """Record telemetry into `path` (.csv or .mcap) for `duration_s` wall seconds, or until
    `until()` is true, carrying out `schedule` meanwhile; returns the summary: frames, gaps,
    lost_frames, events, duration_s, faults (FaultLog.summary), fault_list, overruns (None
    without the counter), reboots (their number) and reboot_list, retries (requests sent again),
    warnings, interrupted. Ctrl-C ends the capture early and keeps the file."""
    start = time.monotonic()
    writer = CaptureWriter(path, board.manifest["telemetry"] if board.manifest else list(board.layout.names),
                           metadata, start_epoch_ns=time.time_ns())
    fields = list(board.layout.names)
    latest: dict[str, float] = {}
    clock = lambda: time.monotonic() - start  # noqa: E731
    watch = BoardWatch(writer, clock, lambda: board.in_flight)
    watch.params = {k.removeprefix("param."): float(v) for k, v in metadata.items() if k.startswith("param.")}
    retries_before = board.retry_count
    pending = sorted(schedule, key=lambda s: s.at_s)
    warnings: list[str] = []
    interrupted = False

    def on_frame(f: Frame) -> None:
        if f.name == "telemetry":
            values = board.layout.decode(f["record"])
            latest.update(values)
            watch.telemetry(f, values)       # a reboot it reveals goes before the frame
            writer.write(clock(), f.seq, values, f["state"])
        else:
            if f.name == "hello" and f["request_seq"] == BOOT_HELLO:
                writer.gaps.last = None      # a reset board numbers its frames from 0 again
            writer.skip(f.seq)
            if f.name == "counters":
                watch.counters_frame(f)

    def done() -> bool:
        if until is not None:
            return until()
        return clock() >= duration_s

    def run_due() -> None:
        while pending and clock() >= pending[0].at_s:
            item = pending.pop(0)
            try:
                if item.kind == "set":
                    board.param_set(item.name, item.value)
                else:
                    status = board.debug(item.name)
                    if status != "ok":
                        raise BoardError(f"DEBUG {item.name} refused: {status}")
            except BoardError as exc:
                warnings.append(f"{item.at_s:g} s: {item.describe()}: {exc}")
                watch.record("note", item.name, item.value, str(exc))

    def reread(w: BoardWatch) -> None:
        try:
            w.table(board.param_list(), w.reread_why)
        except BoardError as exc:
            w.needs_params = False
            warnings.append(f"{clock():.3f} s: the parameters could not be read back: {exc}")
            w.record("note", "", None, f"parameters not read back: {exc}")

    board.frame_listeners.append(on_frame)
    board.event_listeners.append(watch.board_event)
    view = _LiveView(fields, latest, writer, watch) if live else None
    next_counters = 0.0
    try:
        try:
            if arm:
                board.arm()
            while not done():
                if clock() >= next_counters:
                    board.send("counters_request")   # the answer is read by on_frame, never waited for
                    next_counters = clock() + COUNTERS_EVERY_S
                run_due()
                board.pump(0.01, keepalive=arm)
                if watch.needs_params:
                    reread(watch)
                board.telemetry_frames.clear()  # the listener has them
                board.discard("counters")
                if view:
                    view.refresh(clock())
        except KeyboardInterrupt:
            interrupted = True
        if arm:
            board.disarm()
        drain_until = time.monotonic() + DRAIN_S
        while time.monotonic() < drain_until and board.pump(0.02):  # what was already on its way
            board.telemetry_frames.clear()
        board.discard("counters")
    except BaseException as exc:
        if not (writer.count or writer.event_count):   # nothing recorded: no file at all
            writer.abort()
        else:
            writer.close(_file_summary(watch, clock(), board.retry_count - retries_before, warnings,
                                       interrupted, stopped=f"{type(exc).__name__}: {exc}"))
        raise
    finally:
        board.frame_listeners.remove(on_frame)
        board.event_listeners.remove(watch.board_event)
        if view:
            view.stop()
    summary = writer.close(_file_summary(watch, clock(), board.retry_count - retries_before, warnings, interrupted))
    summary.update(fault_list=[{"fault": n, "t_ms": t} for n, t in watch.faults.raised.items()],
                   reboot_list=watch.reboots, warnings=warnings, interrupted=interrupted)
    if watch.counters is not None:
        summary["board_counters"] = watch.counters
    return summary


def _file_summary(watch: BoardWatch, duration_s: float, retries: int, warnings: list[str], interrupted: bool,
                  stopped: str | None = None) -> dict:
    """What the file's summary holds besides the writer's counts (numbers where they are numbers)."""
    extra: dict = {"duration_s": round(duration_s, 3), "faults": watch.faults.summary(),
                   "overruns": watch.overruns.summary(), "reboots": len(watch.reboots), "retries": retries}
    if watch.saturation.summary() is not None:
        extra["duty_saturated_fraction"] = watch.saturation.summary()
    if watch.counters is not None and "tx_dropped" in watch.counters:
        extra["board_tx_dropped"] = watch.counters["tx_dropped"]
    if warnings:
        extra["warnings"] = " | ".join(warnings)
    if interrupted:
        extra["interrupted"] = "yes (Ctrl-C)"
    if stopped:
        extra["stopped"] = stopped
    if extra["overruns"] is None:
        extra["overruns"] = "n/a"
    return extra


class _LiveView:
    """A rich table of the latest value of each field, the frame rate, the gaps, the faults,
    the reboots and the missed periods so far."""

    def __init__(self, fields: list[str], latest: dict[str, float], writer: CaptureWriter, watch: BoardWatch) -> None:
        from rich.live import Live

        self.fields, self.latest, self.writer, self.watch = fields, latest, writer, watch
        self._next = 0.0
        self.live = Live(self._table(0.0), refresh_per_second=LIVE_REFRESH_HZ, transient=True)
        self.live.start()

    def _table(self, elapsed: float):
        from rich.table import Table

        table = Table(title=f"telemetry: {self.writer.count} frames, {self.writer.gaps.lost} lost")
        table.add_column("field")
        table.add_column("latest", justify="right")
        for name in self.fields:
            value = self.latest.get(name)
            table.add_row(name, "-" if value is None else f"{value:.6g}")
        rate = self.writer.count / elapsed if elapsed > 0 else 0.0
        table.add_row("rate [Hz]", f"{rate:.1f}")
        table.add_row("state", " ".join(proto.STATE.names_of(self.watch.state or 0)) or "-")
        table.add_row("faults raised", self.watch.faults.summary())
        table.add_row("reboots", str(len(self.watch.reboots)))
        overruns = self.watch.overruns.summary()
        table.add_row("periods missed", "n/a" if overruns is None else str(overruns))
        return table

    def refresh(self, elapsed: float) -> None:
        if elapsed >= self._next:
            self.live.update(self._table(elapsed))
            self._next = elapsed + 1.0 / LIVE_REFRESH_HZ

    def stop(self) -> None:
        self.live.stop()
