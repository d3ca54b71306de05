"""A closed-loop record for identification: measured angle and applied torque on a time grid.

The board's telemetry carries, every `telemetry_decimation` control periods, the encoder angle y
and the torque u the law applied in that period. Between two frames the board applied torques the
record does not hold; the fit reconstructs them by linear interpolation at the board's own period
(`substeps` = control periods per frame), which is exact for a torque that changes linearly over
one frame and much closer than holding the frame's value for the whole frame.

Where the board compensates the motor's back-EMF with its velocity estimate (motor_backemf = 1,
host.pins' motor model), the torque at the arm is not u but u + K (xh2 - v), K = (gear Kt)^2 / R
[torque unit s/rad]: the estimate lags the true velocity, and the lag acts like an extra inertia
of about K times the lag (measured 1 % of the lever arm's with the board's default motor). The
record then carries the estimate xh2 (`velocity_estimate`) and K (`backemf_gain`), and the fit
applies the same relation.

Lost frames leave gaps: the record is cut into segments of whole frames on the uniform grid,
never across a gap. `check` refuses what cannot give an honest answer, with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kappa.codegen.errors import KappaError

#: fewest segments a fit needs: some to fit, at least one to validate on
MIN_SEGMENTS = 4
#: a record whose torque is at the limit this share of the time is refused (saturated)
MAX_SATURATED_SHARE = 0.5
#: the torque must move by at least this share of the limit (standard deviation), and the angle by
#: at least this many encoder steps (peak to peak), or the record has no excitation
MIN_TORQUE_STD_SHARE = 0.02
MIN_POSITION_STEPS = 20


class IdentificationError(KappaError, ValueError):
    """Data or a fit that cannot give an honest parameter estimate; the message says why.
    Exit status 1 on the command line: the data is at fault, not the command."""

    exit_status = 1


@dataclass(frozen=True)
class Segment:
    """Samples i0 .. i0 + n of the record (n intervals): y[n + 1], u[n + 1], t0."""

    start: int
    y: np.ndarray
    u: np.ndarray
    t0: float
    vhat: np.ndarray | None = None


@dataclass
class Record:
    """t [s], y [position unit], u [torque unit] at the frames; all arrays the same length.

    dt: the frame period [s] (the grid); substeps: control periods per frame (the board's
    telemetry_decimation); torque_limit: |u| bound in force (for the saturation check), or None;
    resolution: encoder step [position unit] (for the excitation check), or None.
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    dt: float
    substeps: int = 1
    torque_limit: float | None = None
    resolution: float | None = None
    kappa: np.ndarray | None = None
    velocity_estimate: np.ndarray | None = None
    backemf_gain: float = 0.0
    source: str = ""
    notes: list[str] = field(default_factory=list)

    @classmethod
    def from_samples(cls, t, y, u, substeps: int = 1, **kwargs) -> "Record":
        """A record from frame times [s] (gaps allowed), angles and torques; dt is the most
        common frame spacing."""
        t, y, u = (np.asarray(v, dtype=float).ravel() for v in (t, y, u))
        if not (len(t) == len(y) == len(u)):
            raise IdentificationError(f"the record's columns differ in length: t {len(t)}, y {len(y)}, u {len(u)}")
        keep = np.isfinite(t) & np.isfinite(y) & np.isfinite(u)
        t, y, u = t[keep], y[keep], u[keep]
        extra = {}
        for key in ("kappa", "velocity_estimate"):
            if kwargs.get(key) is not None:
                extra[key] = np.nan_to_num(np.asarray(kwargs.pop(key), dtype=float).ravel()[keep])
            kwargs.pop(key, None)
        if len(t) < 3:
            raise IdentificationError(f"the record is too short: {len(t)} frames")
        order = np.argsort(t, kind="stable")
        t, y, u = t[order], y[order], u[order]
        extra = {k: v[order] for k, v in extra.items()}
        steps = np.diff(t)
        positive = steps[steps > 0]
        if not len(positive):
            raise IdentificationError("the record's times do not advance")
        values, counts = np.unique(np.round(positive, 9), return_counts=True)
        dt = float(values[np.argmax(counts)])
        return cls(t, y, u, dt, int(substeps), **extra, **kwargs)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def index_runs(self) -> list[tuple[int, int]]:
        """(first, last) indices of the stretches on the uniform grid without a gap."""
        breaks = np.flatnonzero(np.abs(np.diff(self.t) - self.dt) > 0.25 * self.dt)
        starts = np.concatenate([[0], breaks + 1])
        ends = np.concatenate([breaks, [len(self.t) - 1]])
        return list(zip(starts.tolist(), ends.tolist()))

    def segments(self, length_s: float) -> list[Segment]:
        """Consecutive segments of `length_s` (whole frames) inside the gap-free stretches; each
        shares its last sample with the next one's first. A stretch's remainder shorter than half
        a segment is left out."""
        n = max(2, int(round(length_s / self.dt)))
        out = []
        for first, last in self.index_runs():
            i = first
            while last - i >= n // 2 and last - i >= 2:
                j = min(i + n, last)
                if last - j < n // 2:     # the short remainder joins this segment
                    j = last
                vhat = None if self.velocity_estimate is None else self.velocity_estimate[i:j + 1].copy()
                out.append(Segment(i, self.y[i:j + 1].copy(), self.u[i:j + 1].copy(), float(self.t[i]), vhat))
                i = j
        return out

    def saturated_share(self) -> float | None:
        """Share of frames with the torque at its limit (kappa < 1, or |u| at torque_limit)."""
        if self.kappa is not None and np.isfinite(self.kappa).any():
            k = self.kappa[np.isfinite(self.kappa)]
            return float(np.mean(k < 0.999))
        if self.torque_limit:
            return float(np.mean(np.abs(self.u) >= 0.999 * self.torque_limit))
        return None

    def check(self, segment_s: float) -> list[Segment]:
        """The record's segments, or IdentificationError naming what is wrong with it."""
        segments = self.segments(segment_s)
        if len(segments) < MIN_SEGMENTS:
            raise IdentificationError(
                f"the record is too short: {self.duration_s:.2f} s in {len(segments)} gap-free segment(s) of"
                f" {segment_s:g} s; at least {MIN_SEGMENTS} are needed (record longer, or lose fewer frames)")
        limit = self.torque_limit or float(np.max(np.abs(self.u))) or 1.0
        torque_std = float(np.std(self.u))
        steps = (float(np.ptp(self.y)) / self.resolution) if self.resolution else None
        if torque_std < MIN_TORQUE_STD_SHARE * limit or (steps is not None and steps < MIN_POSITION_STEPS):
            moved = f"{float(np.ptp(self.y)):.4g}" + (f" ({steps:.0f} encoder steps)" if steps is not None else "")
            raise IdentificationError(
                f"the record has no excitation: the torque's standard deviation is {torque_std:.3g}"
                f" ({100 * torque_std / limit:.1f} % of the limit {limit:g}) and the angle spans {moved};"
                f" at least {100 * MIN_TORQUE_STD_SHARE:g} % and {MIN_POSITION_STEPS} steps are needed")
        share = self.saturated_share()
        if share is not None and share > MAX_SATURATED_SHARE:
            raise IdentificationError(
                f"the record is saturated {100 * share:.0f} % of the time (the torque at its limit; at most"
                f" {100 * MAX_SATURATED_SHARE:g} % allowed): the law did not act as a law, lower the excitation")
        return segments
