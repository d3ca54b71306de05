"""Numbers that compare runs: tracking error, torque use, saturation, controller cost.

Also the tools to check the closed-loop error dynamics of eq. 14: `fit_error_dynamics` fits
e(t) = exp(-sigma t) (A cos(wd t) + B sin(wd t)) to a simulated error, so sigma and wd can be
compared with the poles (-1 +- j)/h.
"""

from __future__ import annotations

import math
import re

import numpy as np
import scipy.integrate
import scipy.optimize

from kappa.sim.simulate import Trace

#: A sample counts as saturated when |u| >= limit * (1 - SATURATION_TOLERANCE). Not tighter: the
#: fixed-point back end clamps to the limit rounded toward zero in its output format (0.97998 N m
#: for 0.98 at 2^-16), float32 to 0.97999996.
SATURATION_TOLERANCE = 1e-4


def settling_time(t: np.ndarray, e: np.ndarray, band: float) -> float:
    """First time [s] after which |e| stays <= band for the rest of the run; nan if never.

    Returns t[0] if the error never leaves the band, nan if the last sample is outside it
    (or the run contains non-finite errors at the end).
    """
    t = np.asarray(t, dtype=float)
    outside = ~(np.abs(np.asarray(e, dtype=float)) <= band)  # nan counts as outside
    if not outside.any():
        return float(t[0])
    last = int(np.flatnonzero(outside)[-1])
    return float(t[last + 1]) if last + 1 < len(t) else math.nan


#: The lever arm's units: with them the metric keys are rms_error_rad, peak_torque_nm, ...
DEFAULT_UNITS = {"position": "rad", "velocity": "rad/s", "torque": "N m"}


def unit_suffix(unit: str) -> str:
    """A unit as a key suffix: "rad" -> "rad", "N m" -> "nm", "m" -> "m", "N" -> "n"."""
    return re.sub(r"[^a-z0-9]+", "_", unit.lower().replace(" ", "")).strip("_") or "1"


def metric_key(base: str, units: dict[str, str] | None = None) -> str:
    """The key of a metric in the spec's units: metric_key("rms_error", {"position": "m"}) ->
    "rms_error_m". Bases: rms_error, max_error, final_error (position), iae (position s),
    peak_torque, rms_torque (torque); any other base is returned as is."""
    units = units or DEFAULT_UNITS
    position, torque = unit_suffix(units["position"]), unit_suffix(units["torque"])
    return {"rms_error": f"rms_error_{position}", "max_error": f"max_error_{position}",
            "final_error": f"final_error_{position}", "iae": f"iae_{position}_s",
            "peak_torque": f"peak_torque_{torque}", "rms_torque": f"rms_torque_{torque}"}.get(base, base)


def run_metrics(trace: Trace, torque_limit: float, units: dict[str, str] | None = None) -> dict[str, float]:
    """Summary of one run; error e = x1 - r over the whole run, torque = commanded u.

    Keys carry the spec's units (`metric_key`; rms_error_rad and peak_torque_nm for the lever
    arm). The 2 % settling band is 2 % of the largest distance of r from the initial position
    x1(0) (the step height for a step from rest); nan when that distance is 0.
    """
    e = trace.error
    u = trace.u
    step_size = float(np.max(np.abs(trace.r - trace.x1[0]))) if len(trace.r) else 0.0
    band = 0.02 * step_size if step_size > 0.0 else math.nan
    key = lambda base: metric_key(base, units)  # noqa: E731
    motor = {}
    if "duty_saturated" in trace.extras:   # behind the board's motor stage (sim.motor_drive)
        motor["duty_saturated_fraction"] = float(np.nanmean(trace.extras["duty_saturated"]))
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run's numbers are inf, not warnings
        return motor | {
            key("rms_error"): float(np.sqrt(np.mean(e**2))),
            key("max_error"): float(np.max(np.abs(e))),
            key("iae"): float(scipy.integrate.trapezoid(np.abs(e), trace.t)),
            key("final_error"): float(abs(e[-1])),
            "settling_time_2pct_s": settling_time(trace.t, e, band) if math.isfinite(band) else math.nan,
            key("peak_torque"): float(np.max(np.abs(u))),
            key("rms_torque"): float(np.sqrt(np.mean(u**2))),
            "saturated_fraction": float(np.mean(np.abs(u) >= torque_limit * (1.0 - SATURATION_TOLERANCE))),
            "min_kappa": float(np.min(trace.kappa)),
            "wall_time_s": float(trace.wall_time_s),
            "total_wall_time_s": float(trace.total_wall_time_s),
            "diverged": float(trace.diverged_at_s is not None),
        }


def window_metrics(trace: Trace, torque_limit: float, start_s: float, end_s: float,
                   units: dict[str, str] | None = None) -> dict[str, float]:
    """Tracking and torque numbers over the samples with start_s <= t_k <= end_s.

    The same definitions as `run_metrics` restricted to the window (iae integrates over the
    window's samples only); "from_s", "to_s" and "samples" say what was scored. A window without
    samples gives nan.
    """
    keep = (trace.t >= start_s - 1e-12) & (trace.t <= end_s + 1e-12)
    t, e, u = trace.t[keep], trace.error[keep], trace.u[keep]
    key = lambda base: metric_key(base, units)  # noqa: E731
    if not len(t):
        nan = math.nan
        return {"from_s": float(start_s), "to_s": float(end_s), "samples": 0, key("rms_error"): nan,
                key("max_error"): nan, key("iae"): nan, key("peak_torque"): nan, key("rms_torque"): nan,
                "saturated_fraction": nan}
    with np.errstate(over="ignore", invalid="ignore"):
        return {
            "from_s": float(start_s),
            "to_s": float(end_s),
            "samples": int(len(t)),
            key("rms_error"): float(np.sqrt(np.mean(e**2))),
            key("max_error"): float(np.max(np.abs(e))),
            key("iae"): float(scipy.integrate.trapezoid(np.abs(e), t)),
            key("peak_torque"): float(np.max(np.abs(u))),
            key("rms_torque"): float(np.sqrt(np.mean(u**2))),
            "saturated_fraction": float(np.mean(np.abs(u) >= torque_limit * (1.0 - SATURATION_TOLERANCE))),
        }


def _prony_guess(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """(sigma, wd) from the two-term linear recurrence of a uniformly resampled damped sinusoid.

    On a grid of step dt, e_{k+2} = a1 e_{k+1} + a2 e_k with roots z = exp((-sigma +- j wd) dt);
    exact on clean data, so least squares starts at (or next to) the answer.
    """
    grid = np.linspace(t[0], t[-1], len(t))
    dt = grid[1] - grid[0]
    s = np.interp(grid, t, e)
    lhs = np.column_stack([s[1:-1], s[:-2]])
    (a1, a2), *_ = np.linalg.lstsq(lhs, s[2:], rcond=None)
    z = np.roots([1.0, -a1, -a2]).astype(complex)
    z = z[np.argmax(z.imag)]
    sigma = -math.log(abs(z)) / dt
    wd = abs(np.angle(z)) / dt
    return sigma, max(wd, 1e-6)


def fit_error_dynamics(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """Fit e(t) = exp(-sigma s)(A cos(wd s) + B sin(wd s)), s = t - t[0]; return (sigma, wd) [1/s, rad/s].

    A and B enter linearly, so they are solved for inside the residual (variable projection)
    and least squares works on (sigma, wd) alone, started from a Prony estimate. Needs at least
    a few samples per oscillation and the error to decay to 0 (no offset term).
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    if len(t) < 8:
        raise ValueError("fit_error_dynamics needs at least 8 samples")
    s = t - t[0]
    scale = float(np.max(np.abs(e))) or 1.0
    y = e / scale

    def basis(params: np.ndarray) -> np.ndarray:
        sigma, wd = params
        decay = np.exp(-sigma * s)
        return np.column_stack([decay * np.cos(wd * s), decay * np.sin(wd * s)])

    def residual(params: np.ndarray) -> np.ndarray:
        m = basis(params)
        coef, *_ = np.linalg.lstsq(m, y, rcond=None)
        return m @ coef - y

    sigma0, wd0 = _prony_guess(t, y)
    fit = scipy.optimize.least_squares(residual, [sigma0, wd0], x_scale="jac", xtol=1e-15, ftol=1e-15,
                                       gtol=1e-15, method="lm")
    sigma, wd = fit.x
    return float(sigma), float(abs(wd))
