"""A telemetry capture (CSV or MCAP, `kappa telemetry capture` or `kappa identify`'s own) as an
identification Record.

What the fit needs from the capture: the frames while the board was armed (state bit), their board
time t_ms, the encoder angle y and the applied torque u, kappa (for the saturation check), the
velocity estimate xh2 with the motor parameters (back-EMF compensation, see
kappa.sim.identification.record), and
from the metadata the control period and the telemetry decimation (the torques between frames are
interpolated at the board's period), the torque limit in force and the encoder resolution. A
capture without the metadata (an older or hand-made file) is read with the frame spacing alone.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from kappa.codegen import protocol as proto
from kappa.codegen.spec import PlantSpec
from kappa.host.telemetry_log import Capture, read_capture
from kappa.sim.identification.record import IdentificationError, Record

ARMED = proto.STATE.value("armed")
NEEDED = ("t_ms", "y", "u")


def _meta_float(capture: Capture, key: str) -> float | None:
    try:
        value = float(capture.metadata[key])
    except (KeyError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _backemf_gain(capture: Capture) -> float:
    """K = (gear Kt)^2 / R [N m s/rad] where the board compensates back-EMF (host.pins' motor)."""
    values = [_meta_float(capture, f"param.{n}") for n in
              ("motor_backemf", "motor_torque_constant", "motor_gear_ratio", "motor_resistance")]
    if None in values or not values[0]:
        return 0.0
    _, kt, gear, resistance = values
    return (gear * kt) ** 2 / resistance


def record_from_capture(path: Path | str, spec: PlantSpec) -> Record:
    """The armed frames of the capture at `path` as a Record for `spec`; IdentificationError if the
    capture is of another spec or lacks the fields."""
    path = Path(path)
    capture = read_capture(path)
    where = f"capture {path}"
    missing = [f for f in NEEDED if f not in capture.columns]
    if missing:
        raise IdentificationError(f"{where}: no {', '.join(missing)} column(s); identification needs t_ms, y and u")
    spec_name = capture.metadata.get("manifest.spec_name") or capture.metadata.get("board.spec_name")
    if spec_name and spec_name != spec.name:
        raise IdentificationError(f"{where} was recorded on a board running spec {spec_name!r}, not {spec.name!r}:"
                                  " give --spec")
    cols = capture.columns
    keep = np.ones(len(cols["t_ms"]), dtype=bool)
    if "state" in cols:
        state = np.nan_to_num(np.asarray(cols["state"], dtype=float)).astype(int)
        keep = (state & ARMED) != 0
    if not keep.any():
        raise IdentificationError(f"{where}: no frame was recorded while the board was armed (no excitation)")
    t = np.asarray(cols["t_ms"], dtype=float)[keep] / 1000.0
    # one armed stretch: the last one (a board re-armed starts its clock again)
    restart = np.flatnonzero(np.diff(t) < 0)
    first = int(restart[-1] + 1) if len(restart) else 0
    sl = slice(first, None)
    ts = _meta_float(capture, "param.sample_time") or spec.tunable("sample_time").default
    ppr = _meta_float(capture, "param.encoder_ppr")
    limit = _meta_float(capture, "param.torque_limit")
    record = Record.from_samples(
        t[sl], np.asarray(cols["y"], dtype=float)[keep][sl], np.asarray(cols["u"], dtype=float)[keep][sl],
        kappa=np.asarray(cols["kappa"], dtype=float)[keep][sl] if "kappa" in cols else None,
        velocity_estimate=np.asarray(cols["xh2"], dtype=float)[keep][sl] if "xh2" in cols else None,
        backemf_gain=_backemf_gain(capture),
        torque_limit=limit, resolution=2 * math.pi / (4 * ppr) if ppr else None, source=str(path))
    record.substeps = max(1, int(round(record.dt / ts)))
    if capture.problems:
        record.notes.append(f"{sum(p.dropped for p in capture.problems)} unreadable row(s) skipped in {path}")
    return record
