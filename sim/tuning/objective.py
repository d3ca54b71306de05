"""What a candidate is scored on: per-sample metrics in the window, their percentiles, the observer.

Per sample, over the samples t_k in the window (the same selection and definitions as
`sim.metrics.window_metrics`): RMS tracking error, saturated fraction, RMS torque, and the
torque's total variation per second sum |u[k+1] - u[k]| / (t_last - t_first), the chatter a
motor and its gearbox feel. A candidate's score is a percentile over the samples (P95 by
default); a sample that diverged scores +inf, so a candidate that loses any sample above the
percentile's rank scores +inf (numpy's interpolation would give nan between two inf).

Observer stability at the sample time: the discrete ESO error dynamics are linear in the prior
(innovation limit inactive near zero error), so their matrix is the Jacobian of the stored
state's update with respect to the prior, with y and u held; its spectral radius must be < 1.
For the euler form that matrix is I + Ts (A - L C), for zoh and current the eigenvalues are
placed at exp(-Ts/eps) (codegen.observer); the tests check both against those independent forms.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from kappa.codegen import observer
from kappa.codegen.controller import Controller
from kappa.sim.metrics import SATURATION_TOLERANCE
from kappa.sim.tuning.batch import BatchTrace

#: Per-sample metric names (unit-free; the JSON adds units where it names them).
METRICS = ("rms_error", "saturated_fraction", "rms_torque", "torque_variation")


def sample_metrics(trace: BatchTrace, window: tuple[float, float], torque_limit: float) -> dict[str, np.ndarray]:
    """{metric: (samples,)} over the window's control samples; diverged samples get +inf."""
    start, end = window
    keep = (trace.t >= start - 1e-12) & (trace.t <= end + 1e-12)
    t = trace.t[keep]
    e = trace.error[keep]
    u = trace.u[keep]
    with np.errstate(over="ignore", invalid="ignore"):
        out = {
            "rms_error": np.sqrt(np.mean(e**2, axis=0)),
            "saturated_fraction": np.mean(np.abs(u) >= torque_limit * (1.0 - SATURATION_TOLERANCE), axis=0),
            "rms_torque": np.sqrt(np.mean(u**2, axis=0)),
            "torque_variation": (np.sum(np.abs(np.diff(u, axis=0)), axis=0) / (t[-1] - t[0])
                                 if len(t) > 1 else np.zeros(u.shape[1])),
        }
    bad = trace.diverged | ~np.all(np.isfinite(trace.x1[keep]), axis=0)
    for values in out.values():
        values[bad | ~np.isfinite(values)] = np.inf
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}


def percentile(values: np.ndarray, q: float) -> float:
    """numpy's default (linear) percentile, with +inf where an interpolation end is +inf."""
    v = np.sort(np.where(np.isfinite(values), values, np.inf))
    if not len(v):
        return math.nan
    pos = q / 100.0 * (len(v) - 1)
    lo, hi = int(math.floor(pos)), int(math.ceil(pos))
    if math.isinf(v[hi]):
        return math.inf
    return float(np.percentile(v, q))


def observer_matrix(controller: Controller, derived: np.ndarray) -> np.ndarray:
    """The 3x3 matrix of the discrete ESO error dynamics: d(prior[k+1]) / d(prior[k]), y and u held."""
    form = controller.options.discretisation
    prior, y, u = ca.SX.sym("prior", 3), ca.SX.sym("y"), ca.SX.sym("u")
    c_sym = ca.SX.sym("derived", len(controller.derived_names))
    c = {name: c_sym[i] for i, name in enumerate(controller.derived_names)}
    xh = observer.estimate(form, prior, y, c, None)
    nxt = observer.update(form, prior, xh, y, u, c, None)
    jac = ca.Function("eso_jacobian", [prior, y, u, c_sym], [ca.jacobian(nxt, prior)])
    return np.array(jac(np.zeros(3), 0.0, 0.0, derived))


def observer_spectral_radius(controller: Controller, tunables: dict[str, float]) -> float:
    """max |eigenvalue| of `observer_matrix` for these tunables (eps and Ts among them)."""
    derived = controller.derived_values(tunables)
    return float(np.max(np.abs(np.linalg.eigvals(observer_matrix(controller, derived)))))
