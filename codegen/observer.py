"""The extended state observer of eq. 40-45 and its three discretisations.

Continuous ESO (eq. 41 with the "+ b u" term the printed equation omits):

    xh1' = xh2 - O1 (xh1 - y)
    xh2' = xh3 + v - O2 (xh1 - y)        v = b u (+ f_nom when model-assisted)
    xh3' =     - O3 (xh1 - y)            O1, O2, O3 = 3/eps, 3/eps^2, 1/eps^3

so the error dynamics have the matrix Ac = A - L C with a triple eigenvalue at -1/eps.

Discretisations (all hold v constant over the sample, as the ZOH on the torque does):

- ``euler``: forward Euler of the continuous ESO; stable only while |1 - Ts/eps| < 1.
- ``zoh``: exact zero-order-hold discretisation of the continuous ESO, predictive form (the
  estimate for sample k uses y up to k-1); eigenvalues exp(-Ts/eps) for any eps > 0.
- ``current``: the ZOH current estimator of Miklosovic, Radke and Gao (2006): predict with the
  exact discrete model of the triple integrator, then correct with the same sample's y, so the
  law sees no sample of observer lag; the error poles are placed at beta = exp(-Ts/eps).

Each form is described by its derived constants (functions of eps and Ts only, computed at
parameter-set time, never in the step), an `estimate` (what the law uses at sample k) and an
`update` (the stored state for sample k+1).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg

DISCRETISATIONS = ("euler", "zoh", "current")


def observer_gains(eps):
    """(O1, O2, O3) = (3/eps, 3/eps^2, 1/eps^3): the triple pole at -1/eps (eq. 41-45)."""
    return 3.0 / eps, 3.0 / eps**2, 1.0 / eps**3


def error_matrix(eps: float) -> np.ndarray:
    """Ac = A - L C of the continuous estimation error (eq. 42), numerically."""
    o1, o2, o3 = observer_gains(eps)
    return np.array([[-o1, 1.0, 0.0], [-o2, 0.0, 1.0], [-o3, 0.0, 0.0]])


def continuous_derivative(xh, y, v, eps):
    """xh' of the continuous ESO (eq. 41 with + b u); works on SX and floats."""
    o1, o2, o3 = observer_gains(eps)
    e = xh[0] - y
    return ca.vertcat(xh[1] - o1 * e, xh[2] + v - o2 * e, -o3 * e)


# --------------------------------------------------------------------------- derived constants
def constants(form: str, eps, ts) -> dict[str, ca.SX]:
    """The derived constants of `form` as SX expressions in eps [s] and Ts [s]."""
    _check_form(form)
    if form == "euler":
        o1, o2, o3 = observer_gains(eps)
        return {"obs_ts": ts, "obs_ts_o1": ts * o1, "obs_ts_o2": ts * o2, "obs_ts_o3": ts * o3}
    if form == "current":
        beta = ca.exp(-ts / eps)
        return {
            "obs_ts": ts,
            "obs_half_ts2": 0.5 * ts**2,
            "obs_lc1": 1.0 - beta**3,
            "obs_lc2": 1.5 / ts * (1.0 - beta) ** 2 * (1.0 + beta),
            "obs_lc3": (1.0 - beta) ** 3 / ts**2,
        }
    phi, gv, gy = _zoh_closed_form(eps, ts)
    names: dict[str, ca.SX] = {}
    for i in range(3):
        for j in range(3):
            names[f"obs_phi{i + 1}{j + 1}"] = phi[i, j]
    for i in range(3):
        names[f"obs_gv{i + 1}"] = gv[i]
    for i in range(3):
        names[f"obs_gy{i + 1}"] = gy[i]
    return names


def _zoh_closed_form(eps, ts):
    """Phi = expm(Ac Ts), Gv = int_0^Ts expm(Ac s) ds e2, Gy = (I - Phi) e1, in closed form.

    Ac + I/eps = M is nilpotent (Cayley-Hamilton with the triple eigenvalue -1/eps), so
    expm(Ac Ts) = exp(-Ts/eps) (I + Ts M + Ts^2 M^2 / 2) exactly. Since Ac e1 = -L,
    the y-input column is Ac^-1 (Phi - I) L = (I - Phi) e1, and the v column is
    Ac^-1 (Phi - I) e2, with Ac^-1 written out (Ac is a companion matrix, det = -O3).
    """
    o1, o2, o3 = observer_gains(eps)
    ac = ca.SX(3, 3)
    ac[0, 0], ac[0, 1] = -o1, 1.0
    ac[1, 0], ac[1, 2] = -o2, 1.0
    ac[2, 0] = -o3
    m = ac + ca.SX.eye(3) / eps
    phi = ca.exp(-ts / eps) * (ca.SX.eye(3) + ts * m + 0.5 * ts**2 * ca.mtimes(m, m))
    w = phi[:, 1] - ca.vertcat(0, 1, 0)
    z1 = -w[2] / o3
    gv = ca.vertcat(z1, w[0] + o1 * z1, w[1] + o2 * z1)
    gy = ca.vertcat(1, 0, 0) - phi[:, 0]
    return phi, gv, gy


def discrete_matrices(form: str, eps: float, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, Gv, Gy) of x[k+1] = Phi x[k] + Gv v + Gy y by scipy.linalg.expm, as an independent check.

    For ``current`` this is the open-loop triple-integrator model (Gy = 0); its correction gain is
    separate. The ZOH integral comes from the exponential of the augmented matrix [[Ac, B], [0, 0]].
    """
    _check_form(form)
    a_open = np.diag([1.0, 1.0], 1)
    if form == "euler":
        o = np.array(observer_gains(eps))
        return np.eye(3) + ts * error_matrix(eps), ts * np.array([0.0, 1.0, 0.0]), ts * o
    ac = a_open if form == "current" else error_matrix(eps)
    inputs = np.column_stack([[0.0, 1.0, 0.0], np.zeros(3) if form == "current" else observer_gains(eps)])
    aug = np.zeros((5, 5))
    aug[:3, :3], aug[:3, 3:] = ac, inputs
    e = scipy.linalg.expm(aug * ts)
    return e[:3, :3], e[:3, 3], e[:3, 4]


# --------------------------------------------------------------------------- step pieces
def estimate(form: str, prior, y, c: dict):
    """The state estimate the law uses at sample k, from the stored prior and y[k]."""
    if form == "current":
        innovation = y - prior[0]
        return prior + ca.vertcat(c["obs_lc1"], c["obs_lc2"], c["obs_lc3"]) * innovation
    return prior


def update(form: str, prior, current_estimate, y, v, c: dict):
    """The stored observer state for sample k+1, with v = b u (+ f_nom) held over the sample."""
    x1, x2, x3 = prior[0], prior[1], prior[2]
    if form == "euler":
        e = x1 - y
        return ca.vertcat(
            x1 + c["obs_ts"] * x2 - c["obs_ts_o1"] * e,
            x2 + c["obs_ts"] * (x3 + v) - c["obs_ts_o2"] * e,
            x3 - c["obs_ts_o3"] * e,
        )
    if form == "zoh":
        rows = []
        for i in range(3):
            row = c[f"obs_gv{i + 1}"] * v + c[f"obs_gy{i + 1}"] * y
            for j in range(3):
                row += c[f"obs_phi{i + 1}{j + 1}"] * prior[j]
            rows.append(row)
        return ca.vertcat(*rows)
    x1, x2, x3 = current_estimate[0], current_estimate[1], current_estimate[2]
    accel = x3 + v
    return ca.vertcat(x1 + c["obs_ts"] * x2 + c["obs_half_ts2"] * accel, x2 + c["obs_ts"] * accel, x3)


def _check_form(form: str) -> None:
    if form not in DISCRETISATIONS:
        raise ValueError(f"unknown ESO discretisation {form!r}; choose from {', '.join(DISCRETISATIONS)}")
