"""The dashboard's hold on the board: one thread owns the `Board`, everything else asks it.

`Board` is a request/answer client over one serial link and is not thread-safe, so a single
thread (`BoardSession.run`) does all of the link's work: it reads every frame, carries out the
pages' requests one at a time (`submit`), and relays the pages' life signs as heartbeats. The
web server (host.dashboard.server) only reads snapshots and submits requests.

Nothing goes to the board on the session's own account but DISARM. Every other frame it sends is
caused by a page: a parameter set, arm, a reference, a recording's parameter read, and the
heartbeat, which is a page's life sign relayed (the server asks each open page for one with every
update it sends, about 30 times a second, and forwards each answer as HEARTBEAT, or once a
second as COUNTERS_REQUEST; any valid frame keeps an armed board armed). So the board's own
heartbeat timeout is the page's: a page that closes, hangs, or loses its connection stops the
heartbeat, and the board disarms itself `heartbeat_timeout` after the last life sign. When the
last page closes its connection the session also sends DISARM at once; and while the board is
armed with no live page, it refuses every request but DISARM.

What the board does is watched as `kappa telemetry capture` watches it (its `BoardWatch`):
faults, reboots (the parameter table is read again after one), missed control periods; frames
lost on the link are counted from the sequence numbers. Rows go to the pages decimated by board
time for display only (at most DISPLAY_MAX_HZ); a recording (host.dashboard.recorder) gets
every frame.
"""

from __future__ import annotations

import math
import queue
import re
import threading
import time
from collections import deque
from concurrent.futures import Future
from typing import Callable

from kappa.codegen import protocol as proto
from kappa.codegen.errors import KappaError
from kappa.host.board import Board, BoardError, BoardEvent, BoardRefused, Hello
from kappa.host.emulator import F_CPU_HZ
from kappa.host.protocol import Frame
from kappa.host.telemetry_capture import BoardWatch
from kappa.host.telemetry_log import GapCounter

HEARTBEAT_MIN_GAP_S = 0.02   # life signs relayed at most this often (the pages send about 30 a second)
COUNTERS_EVERY_S = 1.0       # one relayed life sign a second goes as COUNTERS_REQUEST (loop load, uptime)
PAGE_ALIVE_S = 1.0           # a page whose last life sign is older than this counts as gone
DISPLAY_MAX_HZ = 100.0       # rows per second of board time sent to the pages, at most
ROWS_KEPT = 3000             # display rows kept for a page that connects (30 s at 100 Hz)
EVENTS_KEPT = 500
RATE_WINDOW_MS = 2000.0      # board time over which the telemetry rate is measured
ARMED = proto.STATE.value("armed")
FAULT_BITS = [c for c in proto.STATE.codes if c.name.startswith("fault_")]


class SessionRefused(KappaError):
    """A request the session refuses without asking the board (see the module doc)."""


class EventLog:
    """The events the session's BoardWatch records (its `writer`), kept for the pages."""

    def __init__(self) -> None:
        self._items: deque[dict] = deque(maxlen=EVENTS_KEPT)
        self.total = 0
        self._lock = threading.Lock()

    def event(self, t_host_s: float, kind: str, name: str = "", value: float | None = None, text: str = "",
              seq: int | None = None, state: int | None = None, t_ms: float | None = None) -> None:
        with self._lock:
            self._items.append({"i": self.total, "t_host_s": round(t_host_s, 3), "kind": kind, "name": name,
                                "value": value, "text": text, "t_ms": t_ms})
            self.total += 1

    def since(self, cursor: int) -> tuple[int, list[dict]]:
        with self._lock:
            return self.total, [e for e in self._items if e["i"] >= cursor]


def mode_options(doc: str, lo: float, hi: float) -> list[list] | None:
    """[[value, label], ...] of an int parameter whose doc names every value ("...: 0 step,
    1 harmonic, 2 ..."), for a select on the page; None where it does not."""
    names = dict((int(v), label.strip()) for v, label in re.findall(r"(\d+) ([a-z][a-z \-]*?)(?=,|$)",
                                                                    doc.partition(":")[2]))
    values = list(range(int(lo), int(hi) + 1))
    return [[v, names[v]] for v in values] if values and all(v in names for v in values) else None


def parameter_rows(board: Board) -> list[dict]:
    """Every parameter of the board's table, with bounds, units and docs from the manifest (spec
    tunables) and codegen.protocol (board parameters) and the value the board holds now."""
    docs = {p["name"]: p for p in (board.manifest or {}).get("parameters", [])}
    board_params = {p.name: p for p in proto.BOARD_PARAMS}
    rows = []
    for info in board.param_list():
        if info.name in docs:
            p = docs[info.name]
            lo, hi, default, unit, doc, group = p["min"], p["max"], p["default"], p["unit"], p["doc"], "controller"
        elif info.name in board_params:
            p = board_params[info.name]
            lo, hi, default, unit, doc, group = p.min, p.max, p.default, p.unit, p.doc, "board"
        else:    # a parameter neither knows: the board's own bounds
            lo, hi, default, unit, doc, group = info.min, info.max, info.default, info.unit, "", "board"
        rows.append({"name": info.name, "id": info.id, "group": group, "kind": info.kind, "unit": unit,
                     "min": float(lo), "max": float(hi), "default": float(default), "value": info.value,
                     "doc": doc, "options": mode_options(doc, lo, hi) if info.kind == "int" else None})
    return rows


def delivered_torque(u: float, velocity: float, params: dict[str, float]) -> tuple[float, float]:
    """(duty, torque) of the board's DC-motor model (firmware/src/motor.c): the duty it puts on the
    H-bridge for torque u at the ESO's velocity (clamped to +-1 there), and the torque that duty
    gives at that velocity, G Kt (duty Vs - Kt G w) / R. Equal to u unless the duty saturates (or
    back-EMF compensation is off)."""
    kt, r = params["motor_torque_constant"], params["motor_resistance"]
    vs, gear = params["motor_supply_voltage"], params["motor_gear_ratio"]
    emf = kt * gear * velocity
    duty = (r * u / (gear * kt) + (emf if params["motor_backemf"] else 0.0)) / vs
    clamped = max(-1.0, min(1.0, duty))
    return duty, gear * kt * (clamped * vs - emf) / r


class BoardSession:
    """The board's thread and what the pages read (see the module doc).

    Thread-safe for the server: `submit`, the request helpers (`set_param`, `arm`, ...),
    `page_opened`/`page_closed`/`page_alive`, `rows_since`, `events.since`, `status`, `info`,
    `params`."""

    def __init__(self, board: Board, hello: Hello, recordings=None, port: str = "") -> None:
        if board.layout is None:
            raise BoardError("the dashboard needs the manifest of the board's firmware (telemetry layout)")
        self.board, self.hello, self.port = board, hello, port
        self.recordings = recordings            # host.dashboard.recorder.Recordings, or None
        self._start = time.monotonic()
        self.events = EventLog()
        self.watch = BoardWatch(self.events, self.clock, lambda: board.in_flight)
        self.gaps = GapCounter()
        self._commands: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._rows: deque[dict] = deque(maxlen=ROWS_KEPT)
        self._row_total = 0
        self._last_display_ms: float | None = None
        self._recent_ms: deque[float] = deque()
        self.latest: dict[str, float] = {}
        self.state: int | None = None
        self.counters: dict | None = None
        self.step_cycles_max = 0
        self.duty_saturated = 0                 # frames whose duty the motor model clamps
        self.duty_last: float | None = None
        self.link_error: str | None = None
        self.listeners: list[Callable[[dict], None]] = []   # called with every display row (Foxglove)
        # page liveness: the server counts life signs, the board thread relays them
        self._pages = 0
        self._alive_seq = 0
        self._relayed_seq = 0
        self._last_alive = 0.0
        self._last_relay = 0.0
        self._next_counters = 0.0
        self.heartbeats_relayed = 0
        # board time when the last life sign was relayed: the newest frame's t_ms plus the host time
        # since it arrived (the frame's own age would otherwise count as part of a heartbeat's delay)
        self.last_relay_t_ms: float | None = None
        self._latest_arrival = 0.0              # host time (monotonic) the newest telemetry frame arrived
        self._counters_sent: float | None = None
        self.link_rtt_ms: float | None = None   # the last COUNTERS_REQUEST -> COUNTERS round trip, host time
        # the armed bit's changes: board time, and the board time of the last life sign relayed before
        self.armed_edges: deque[dict] = deque(maxlen=50)
        self.params_version = 0
        self._params: dict[str, dict] = {r["name"]: r for r in parameter_rows(board)}
        self.watch.params = {name: r["value"] for name, r in self._params.items()}
        board.frame_listeners.append(self._on_frame)
        board.event_listeners.append(self._on_board_event)
        board.event_listeners.append(self.watch.board_event)

    # ------------------------------------------------------------------ thread
    def clock(self) -> float:
        return time.monotonic() - self._start

    def start(self) -> "BoardSession":
        self._thread = threading.Thread(target=self.run, name="kappa-dashboard-board", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Disarm (if the link still works), finish a recording, and end the thread."""
        if self._thread is not None and self._thread.is_alive():
            done = self.submit(self._shutdown, guard=False)
            try:
                done.result(timeout_s)
            except Exception:  # noqa: BLE001: stopping anyway; the board disarms on its heartbeat timeout
                pass
            self._stop.set()
            self._thread.join(timeout_s)
        self.board.frame_listeners.remove(self._on_frame)
        self.board.event_listeners.remove(self._on_board_event)
        self.board.event_listeners.remove(self.watch.board_event)

    def _shutdown(self, board: Board) -> None:
        try:
            if self.armed:
                board.disarm()
        finally:
            if self.recordings is not None:
                self.recordings.stop_all(board)

    def run(self) -> None:
        """The board thread: requests, relayed heartbeats, frames, until `stop`."""
        while not self._stop.is_set():
            try:
                self._run_commands()
                self._relay()
                self.board.pump(0.005)
                self.board.telemetry_frames.clear()       # the frame listener has them
                self.board.discard("counters")
                self.board.discard("hello")               # boot HELLOs (BoardWatch has seen them)
                self._reread_if_needed()
            except (BoardError, OSError) as exc:          # the link failed: say so, stop asking it
                self.link_error = str(exc)
                self.events.event(self.clock(), "note", "link", None, f"the link failed: {exc}")
                self._stop.set()
                self._fail_commands(exc)
                if self.recordings is not None:
                    self.recordings.stop_all(stopped=f"the link failed: {exc}")

    def _run_commands(self) -> None:
        while True:
            try:
                fn, future, guard = self._commands.get_nowait()
            except queue.Empty:
                return
            if not future.set_running_or_notify_cancel():
                continue
            try:
                if guard and self.armed and not self.page_is_alive():
                    raise SessionRefused("the board is armed and no dashboard page is open: only DISARM is sent")
                future.set_result(fn(self.board))
            except BaseException as exc:  # noqa: BLE001: the caller gets it
                future.set_exception(exc)

    def _fail_commands(self, exc: BaseException) -> None:
        while True:
            try:
                _, future, _ = self._commands.get_nowait()
            except queue.Empty:
                return
            if future.set_running_or_notify_cancel():
                future.set_exception(exc)

    def submit(self, fn: Callable[[Board], object], guard: bool = True) -> Future:
        """Run fn(board) in the board thread; the Future has its result. guard: refused while the
        board is armed and no page is alive (every request but DISARM)."""
        future: Future = Future()
        if self._stop.is_set():
            future.set_exception(SessionRefused(f"the link to the board is closed: {self.link_error or 'stopped'}"))
            return future
        self._commands.put((fn, future, guard))
        return future

    # ------------------------------------------------------------------ pages
    def page_opened(self) -> None:
        with self._lock:
            self._pages += 1
            self._last_alive = time.monotonic()
        self._page_event("a page connected")

    def page_closed(self) -> None:
        """A page's connection closed; the last one to go disarms the board at once."""
        with self._lock:
            self._pages = max(0, self._pages - 1)
            last = self._pages == 0
        armed = self.armed
        self._page_event("the last page closed" + (": DISARM sent" if armed else "") if last else "a page closed")
        if last and armed:
            self.submit(lambda board: board.disarm(), guard=False)

    def _page_event(self, text: str) -> None:
        """On the pages' event list only (a recording's events are the board's)."""
        self.events.event(self.clock(), "page", "", None, text, None, self.state, self.latest.get("t_ms"))

    def page_alive(self) -> None:
        """A page's life sign (its answer to an update): relayed to the board as a heartbeat."""
        with self._lock:
            self._alive_seq += 1
            self._last_alive = time.monotonic()

    def page_is_alive(self) -> bool:
        with self._lock:
            return self._pages > 0 and time.monotonic() - self._last_alive < PAGE_ALIVE_S

    @property
    def pages(self) -> int:
        return self._pages

    def _relay(self) -> None:
        now = time.monotonic()
        with self._lock:
            due = self._alive_seq != self._relayed_seq and now - self._last_relay >= HEARTBEAT_MIN_GAP_S
            if due:
                self._relayed_seq = self._alive_seq
        if not due:
            return
        if now >= self._next_counters:
            self.board.send("counters_request")     # answered in _on_frame, never waited for
            self._counters_sent = now
            self._next_counters = now + COUNTERS_EVERY_S
        else:
            self.board.heartbeat()
        self._last_relay = now
        self.heartbeats_relayed += 1
        t_ms = self.latest.get("t_ms")
        self.last_relay_t_ms = None if t_ms is None else t_ms + 1000.0 * (now - self._latest_arrival)

    # ------------------------------------------------------------------ frames
    def _on_frame(self, f: Frame) -> None:
        values = self.board.layout.decode(f["record"]) if f.name == "telemetry" else None
        if self.recordings is not None:
            self.recordings.frame(f, values)
        if values is None:
            if f.name == "hello" and f["request_seq"] == 0xFFFF:
                self.gaps.last = None             # a reset board numbers its frames from 0 again
            self.gaps.feed(f.seq)
            if f.name == "counters":
                if self._counters_sent is not None:
                    self.link_rtt_ms = 1000.0 * (time.monotonic() - self._counters_sent)
                    self._counters_sent = None
                self.watch.counters_frame(f)
                self.counters = dict(f.fields)
            return
        self.gaps.feed(f.seq)
        self.watch.telemetry(f, values)
        if self.state is None or (self.state ^ f["state"]) & ARMED:
            self.armed_edges.append({"t_ms": values.get("t_ms"), "armed": bool(f["state"] & ARMED),
                                     "t_host_s": round(self.clock(), 3), "state": f["state"],
                                     "last_relay_t_ms": self.last_relay_t_ms, "link_rtt_ms": self.link_rtt_ms})
        self.state = f["state"]
        self.latest = values
        self._latest_arrival = time.monotonic()
        t_ms = float(values.get("t_ms", 0.0))
        self._recent_ms.append(t_ms)
        while self._recent_ms and (self._recent_ms[0] < t_ms - RATE_WINDOW_MS or self._recent_ms[0] > t_ms):
            self._recent_ms.popleft()
        self.step_cycles_max = max(self.step_cycles_max, int(values.get("step_cycles", 0)))
        row = self._display_row(f, values, t_ms)
        if row is None:
            return
        for listener in list(self.listeners):
            listener(row)

    def _display_row(self, f: Frame, values: dict[str, float], t_ms: float) -> dict | None:
        params = {n: r["value"] for n, r in self._params.items()}
        u, velocity = values.get("u", 0.0), values.get("xh2", 0.0)
        try:
            duty, u_delivered = delivered_torque(u, velocity, params)
        except KeyError:        # firmware without the motor parameters
            duty, u_delivered = math.nan, u
        if abs(duty) > 1.0:
            self.duty_saturated += 1
        self.duty_last = duty
        last = self._last_display_ms
        if last is not None and last <= t_ms < last + 1000.0 / DISPLAY_MAX_HZ - 0.5:
            return None         # for display only: the recording has every frame
        self._last_display_ms = t_ms
        row = {"t": t_ms / 1000.0, **{k: float(v) for k, v in values.items()}, "state": f["state"], "seq": f.seq,
               "e": values.get("y", 0.0) - values.get("r", 0.0), "u_delivered": u_delivered, "duty": duty}
        with self._lock:
            row["i"] = self._row_total
            self._rows.append(row)
            self._row_total += 1
        return row

    def rows_since(self, cursor: int) -> tuple[int, list[dict]]:
        with self._lock:
            if cursor >= self._row_total:
                return self._row_total, []
            return self._row_total, [r for r in self._rows if r["i"] >= cursor]

    # ------------------------------------------------------------------ events and parameters
    def _on_board_event(self, e: BoardEvent) -> None:
        if e.kind == "param" and e.name in self._params:
            self._params[e.name] = {**self._params[e.name], "value": e.value}
            self.params_version += 1

    def _reread_if_needed(self) -> None:
        recording_needs = self.recordings is not None and self.recordings.needs_params()
        if not (self.watch.needs_params or recording_needs):
            return
        why = self.watch.reread_why or "read back"
        try:
            rows = parameter_rows(self.board)
        except BoardError as exc:
            self.watch.needs_params = False
            self.watch.record("note", "", None, f"parameters not read back: {exc}")
            return
        self._params = {r["name"]: r for r in rows}
        self.params_version += 1
        self.watch.table([_Row(r["name"], r["value"]) for r in rows], why)
        if self.recordings is not None:
            self.recordings.table([_Row(r["name"], r["value"]) for r in rows])

    def params(self) -> list[dict]:
        return list(self._params.values())

    # ------------------------------------------------------------------ requests (any thread)
    def set_param(self, name: str, value: float) -> dict:
        """Ask the board to apply `value`; returns {"ok", "name", "applied"} or, refused,
        {"ok": False, "status", "reason", "kept"} (the board's reason and the value it keeps)."""
        def work(board: Board) -> dict:
            try:
                board.param_id(name)
            except BoardError as exc:
                return {"ok": False, "name": name, "status": "unknown_param", "reason": str(exc), "kept": None}
            try:
                applied = board.param_set(name, value)
            except BoardRefused as exc:
                reason = f"{exc}{self._bounds(name)}"
                self.watch.record("note", name, value, reason)
                if self.recordings is not None:
                    self.recordings.note(name, value, reason)
                kept = exc.value if exc.value is not None else self._params.get(name, {}).get("value")
                return {"ok": False, "name": name, "status": exc.status, "reason": reason, "kept": kept}
            return {"ok": True, "name": name, "applied": applied, "unit": board.param_unit(name)}
        return self.submit(work).result()

    def _bounds(self, name: str) -> str:
        r = self._params.get(name)
        if r is None:
            return ""
        return f"; allowed [{r['min']:g}, {r['max']:g}] {r['unit']}".rstrip()

    def read_param(self, name: str) -> float:
        """PARAM_GET on the board (the value it holds, not the session's copy)."""
        return self.submit(lambda board: board.param_get(name)).result()

    def arm(self) -> None:
        self.submit(lambda board: board.arm()).result()

    def disarm(self) -> None:
        self.submit(lambda board: board.disarm(), guard=False).result()

    def reference(self, r: float) -> None:
        """A streamed reference (reference_mode 3): held by the board until the next one."""
        self.submit(lambda board: board.reference(r, 0.0, 0.0)).result()

    def call(self, fn: Callable[[Board], object], guard: bool = True):
        """Run fn(board) in the board thread and wait for its result."""
        return self.submit(fn, guard).result()

    # ------------------------------------------------------------------ what the pages read
    @property
    def armed(self) -> bool:
        if self.state is not None:
            return bool(self.state & ARMED)
        return self.watch.expect_armed

    def period_cycles(self) -> float:
        sample_time = self._params.get("sample_time", {}).get("value")
        return float(sample_time) * F_CPU_HZ if sample_time else math.nan

    def telemetry_rate_hz(self) -> float | None:
        """Frames per second of board time over the last RATE_WINDOW_MS of it."""
        ms = list(self._recent_ms)
        if len(ms) < 2 or ms[-1] <= ms[0]:
            return None
        return (len(ms) - 1) / ((ms[-1] - ms[0]) / 1000.0)

    def info(self) -> dict:
        manifest = self.board.manifest or {}
        return {**self.hello.to_json(), "port": self.port, "spec_doc": manifest.get("spec", {}).get("doc", ""),
                "manifest_spec_hash": manifest.get("spec", {}).get("hash", ""),
                "units": manifest.get("units", {}), "ranges": manifest.get("ranges", {}),
                "input_bounds": manifest.get("input_bounds"), "f_cpu_hz": F_CPU_HZ}

    def status(self) -> dict:
        state = self.state if self.state is not None else 0
        period = self.period_cycles()
        counters = dict(self.counters) if self.counters else None
        step = self.latest.get("step_cycles")
        load = {"period_cycles": period,
                "step_cycles": step, "step_load": step / period if step is not None and period else None,
                "step_cycles_max": self.step_cycles_max,
                "period_cycles_max": counters.get("period_cycles_max") if counters else None}
        if load["period_cycles_max"] is not None and period:
            load["period_load_max"] = load["period_cycles_max"] / period
        return {
            "armed": self.armed, "state": state, "state_names": proto.STATE.names_of(state),
            "faults": [{"name": c.name, "doc": c.doc} for c in FAULT_BITS if state & c.value],
            "t_ms": self.latest.get("t_ms"), "telemetry_rate_hz": self.telemetry_rate_hz(),
            "lost_frames": self.gaps.lost, "gaps": self.gaps.gaps,
            "overruns": self.watch.overruns.count, "overrun_total": self.latest.get("overruns"),
            "reboots": [dict(r) for r in self.watch.reboots],
            "duty_saturated": self.duty_saturated, "duty": self.duty_last,
            "counters": counters, "load": load, "retries": self.board.retry_count,
            "pages": self._pages, "heartbeats_relayed": self.heartbeats_relayed,
            "last_relay_t_ms": self.last_relay_t_ms, "armed_edges": list(self.armed_edges),
            "link_rtt_ms": self.link_rtt_ms,
            "link_error": self.link_error,
            "recording": self.recordings.status() if self.recordings is not None else None,
        }


class _Row:
    """A parameter row as BoardWatch.table reads it (name, value)."""

    def __init__(self, name: str, value: float) -> None:
        self.name, self.value = name, value
