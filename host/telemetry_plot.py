"""Plot a telemetry capture with the paper's panels: angle and reference, error, torque, kappa.

Everything on the plot comes from the capture itself: the units of the axes from the file's
header or schema, the spec's name in the title, and the dashed torque bound from the
parameters in force at each moment (the capture's `param.torque_limit` at the start, then each
parameter event; the manifest's input bounds when the spec has no torque_limit). Reboots,
faults, parameter changes, missed periods and what the reader could not read are marked where
they happened. The time axis is the board's own clock (t_ms, exact), joined across a reboot by
the host's clock.

The capture's panels are drawn here rather than by sim.plots.plot_runs, which draws a
simulation's fixed units and one constant bound.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from kappa.host.telemetry_capture import FaultLog, OverrunCount
from kappa.host.telemetry_log import Capture, CaptureFileError, read_capture

#: Telemetry fields the panels need (names from the manifest's telemetry layout).
REQUIRED = ("y", "r", "u", "kappa")
LIMIT_PARAMETER = "torque_limit"
_PANEL_HEIGHT_IN, _WIDTH_IN = 2.1, 8.0


def _capture(source: Path | Capture) -> Capture:
    return source if isinstance(source, Capture) else read_capture(source)


def plot_time(cap: Capture) -> np.ndarray:
    """Seconds from the first frame on the board's clock; after a reboot (t_ms going back) the
    next boot's clock continues from the host's time of its first frame."""
    c = cap.columns
    host = c["t_host_s"]
    if "t_ms" not in c:
        return host - host[0] if len(host) else host
    t_ms = c["t_ms"] * 1e-3
    t = np.empty_like(t_ms)
    starts = [0, *(np.flatnonzero(np.diff(t_ms) < 0) + 1).tolist(), len(t_ms)]
    step = float(np.median(np.diff(t_ms))) if len(t_ms) > 1 else 0.0
    for a, b in zip(starts[:-1], starts[1:]):
        # the next boot starts at the host's time of its first frame, never before the last boot
        # ended (the two clocks drift apart: an emulated board on a busy machine runs slow)
        begin = max(host[a] - host[0], t[a - 1] + max(step, 0.0)) if a else 0.0
        t[a:b] = begin + (t_ms[a:b] - t_ms[a])
    return t


def _event_time(cap: Capture, t: np.ndarray, event: dict) -> float:
    """An event's place on the plot's time axis: the frame that revealed it (by sequence
    number, the first at or after the event), else interpolated between the frames before and
    after it by the host's clock (the order of events and frames is the capture's)."""
    host = cap.columns["t_host_s"]
    t_event = event.get("t_host_s") or 0.0
    seq = event.get("seq")
    if seq is not None:
        later = np.flatnonzero(host >= t_event - 1e-9)
        same = [i for i in later[:64] if cap.columns["seq"][i] == seq]
        if same:
            return float(t[same[0]])
    if not len(host):
        return float(t_event)
    j = int(np.searchsorted(host, t_event, side="right"))   # frames 0..j-1 came before it
    if j == 0:
        return float(t[0] - (host[0] - t_event))
    if j == len(host):
        return float(t[-1] + (t_event - host[-1]))
    span = host[j] - host[j - 1]
    share = (t_event - host[j - 1]) / span if span > 0 else 1.0
    return float(t[j - 1] + share * (t[j] - t[j - 1]))


def _event_label(e: dict) -> str:
    kind, name, value = e.get("kind", ""), e.get("name", ""), e.get("value")
    if kind == "param":
        return f"{name} = {value:g}" if value is not None else name
    if kind == "reboot":
        return f"reboot ({name})" if name and name != "unknown" else "reboot"
    if kind in ("fault", "debug"):
        return name if kind == "fault" else f"DEBUG {name}"
    if kind == "params":
        return f"parameters {name}"
    return kind if not name or name == "host" else f"{kind} ({name})"


def capture_events(path: Path | Capture, kinds: tuple[str, ...] = ("reboot", "fault", "param", "params",
                                                                   "debug")) -> list[tuple[float, str]]:
    """The events of the capture to mark (reboots, faults, parameter changes, DEBUG actions;
    for a capture without events, the faults of its summary), and the first frame whose overrun
    counter moved (labelled with how many periods the capture missed in all), as (time [s] on
    the plot's axis, label), in time order."""
    cap = _capture(path)
    if len(cap) == 0:
        return []
    t = plot_time(cap)
    if cap.events:
        events = [(_event_time(cap, t, e), _event_label(e)) for e in cap.events if e.get("kind") in kinds]
    elif "t_ms" in cap.columns:
        t_ms = cap.columns["t_ms"]
        events = [((tm - t_ms[0]) * 1e-3, name) for name, tm in FaultLog.items(cap.summary.get("faults", "none"))]
    else:
        events = []
    if OverrunCount.FIELD in cap.columns:
        counter = cap.columns[OverrunCount.FIELD]
        moved = np.flatnonzero(np.diff(counter) > 0)
        if moved.size:
            missed = cap.summary.get("overruns")
            if not isinstance(missed, int):
                missed = OverrunCount.missed(counter[0], counter[-1])
            events.append((float(t[moved[0] + 1]), f"overruns ({missed})"))
    return sorted(events, key=lambda e: e[0])   # stable: events at one time keep the capture's order


def limit_in_force(cap: Capture, t: np.ndarray | None = None,
                   name: str = LIMIT_PARAMETER) -> tuple[np.ndarray, np.ndarray] | None:
    """(times, values) of a parameter in force over the capture, a step function: the value
    at the start from the metadata, then each parameter event (a reset: its default). None if
    the capture does not record the parameter."""
    start = cap.metadata.get(f"param.{name}")
    if start is None:
        return None
    t = plot_time(cap) if t is None else t
    times, values = [float(t[0]) if len(t) else 0.0], [float(start)]
    default = cap.metadata.get(f"param_default.{name}")
    for e in cap.events:
        if e.get("kind") == "param" and e.get("name") == name and e.get("value") is not None:
            value = float(e["value"])
        elif e.get("kind") == "params" and e.get("name") == "reset" and default is not None:
            value = float(default)
        else:
            continue
        times.append(_event_time(cap, t, e))
        values.append(value)
    end = float(t[-1]) if len(t) else times[-1]
    times.append(max(end, times[-1]))
    values.append(values[-1])
    return np.array(times), np.array(values)


def capture_as_trace(path: Path | Capture, label: str = "board") -> SimpleNamespace:
    """The capture as the duck-typed trace `sim.plots.plot_runs` draws (measured angle as x1)."""
    cap = _capture(path)
    missing = [f for f in REQUIRED if f not in cap.columns]
    if missing:
        raise CaptureFileError(f"{path}: telemetry lacks the fields {missing} the plot needs")
    if len(cap) == 0:
        raise CaptureFileError(f"{path}: the capture holds no frames")
    c = cap.columns
    t = plot_time(cap)
    return SimpleNamespace(t=t, x1=c["y"], r=c["r"], error=c["y"] - c["r"], u=c["u"],
                           kappa=c["kappa"], reports_kappa=True, label=label)


def _broken_at_reboots(cap: Capture, trace: SimpleNamespace) -> SimpleNamespace:
    """The trace with a NaN point between two boots, so no line is drawn across a reboot."""
    if "t_ms" not in cap.columns:
        return trace
    cuts = np.flatnonzero(np.diff(cap.columns["t_ms"]) < 0) + 1
    if not cuts.size:
        return trace
    def cut(a):
        return np.insert(np.asarray(a, dtype=float), cuts, np.nan)
    return SimpleNamespace(**{k: cut(v) if isinstance(v, np.ndarray) else v for k, v in vars(trace).items()})


def problem_lines(cap: Capture, path: Path | str, most: int = 5) -> list[str]:
    """What the reader could not read, one line each (at most `most`, then how many more)."""
    if not cap.problems:
        return []
    rows = len(cap) + cap.dropped
    head = (f"{path}: {cap.dropped} of {rows} rows or records could not be read and are not plotted"
            if cap.dropped else f"{path}: read with {len(cap.problems)} problem(s)")
    lines = [f"{head}; {p.line()}" if i == 0 else f"{path}: {p.line()}" for i, p in enumerate(cap.problems[:most])]
    if len(cap.problems) > most:
        lines.append(f"{path}: ... and {len(cap.problems) - most} more problems of the same kinds")
    return lines


def plot_capture(path: Path | Capture, out: Path, torque_limit: float | None = None, title: str | None = None) -> Path:
    """The capture's panels as a PNG at `out`; torque_limit overrides the capture's own bound."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cap = _capture(path)
    trace = capture_as_trace(cap)
    lines = _broken_at_reboots(cap, trace)
    units = cap.units
    name = cap.metadata.get("manifest.spec_name") or cap.metadata.get("board.spec_name") or ""
    fig = Figure(figsize=(_WIDTH_IN, _PANEL_HEIGHT_IN * 4 + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    angle, error, torque, kappa = fig.subplots(4, 1, sharex=True, squeeze=False)[:, 0]
    for ax in (angle, error, torque, kappa):
        ax.grid(True, alpha=0.3)
    angle.plot(lines.t, lines.r, "k--", lw=1.2, label="reference r")
    angle.plot(lines.t, lines.x1, lw=1.2, label="measured y")
    error.plot(lines.t, lines.error, lw=1.0)
    torque.plot(lines.t, lines.u, lw=1.0, label="u")
    if torque_limit is not None:
        bound = (np.array([trace.t[0], trace.t[-1]]), np.array([torque_limit, torque_limit]))
        bound_label = f"+-{torque_limit:g} (given)"
    else:
        bound = limit_in_force(cap, trace.t)
        bound_label = f"+-{LIMIT_PARAMETER} in force"
        if bound is None and "manifest.input_bounds" in cap.metadata:
            lo, hi = (float(x) for x in cap.metadata["manifest.input_bounds"].split())
            bound = (np.array([trace.t[0], trace.t[-1]]), np.array([hi, hi]))
            bound_label = f"input bounds [{lo:g}, {hi:g}]"
    if bound is not None:
        times, values = bound
        torque.step(times, values, where="post", color="k", ls="--", lw=0.9, label=bound_label)
        torque.step(times, -values, where="post", color="k", ls="--", lw=0.9)
    kappa.plot(lines.t, lines.kappa, lw=1.0)
    for i, (t_event, label) in enumerate(capture_events(cap)):
        for ax in (angle, error, torque, kappa):
            ax.axvline(t_event, color="tab:red", ls=":", lw=1.2)
        angle.annotate(label, (t_event, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12 - 11 * (i % 3)),
                       textcoords="offset points", color="tab:red", fontsize="small")
    unit_y, unit_u = units.get("y", ""), units.get("u", "")
    angle.set_ylabel(f"y, r [{unit_y}]" if unit_y else "y, r")
    error.set_ylabel(f"error y - r [{unit_y}]" if unit_y else "error y - r")
    torque.set_ylabel(f"u [{unit_u}]" if unit_u else "u")
    kappa.set_ylabel("kappa [-]")
    kappa.set_ylim(-0.05, 1.05)
    kappa.set_xlabel("time [s] (board clock)")
    angle.legend(loc="best", fontsize="small")
    torque.legend(loc="best", fontsize="small")
    where = Path(path).name if not isinstance(path, Capture) else "capture"
    fig.suptitle(title or f"telemetry: {where}" + (f" ({name})" if name else ""))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, format="png")
    return out
