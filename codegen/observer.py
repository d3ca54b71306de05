"""The extended state observer of eq. 40-45 and its three discretisations.

Continuous ESO (eq. 41 with the "+ b u" term the printed equation omits):

    xh1' = xh2 - O1 (xh1 - y)
    xh2' = xh3 + v - O2 (xh1 - y)        v = b u (+ f_nom when model-assisted)
    xh3' =     - O3 (xh1 - y)            O1, O2, O3 = 3/eps, 3/eps^2, 1/eps^3

so the error dynamics have the matrix Ac = A - L C with a triple eigenvalue at -1/eps.

The discrete forms keep the third state in torque units, d = xh3 / b [N m]: the perturbation as
the input torque that would cause it. Then the ESO's input is the torque itself (u, plus f_nom / b
when model-assisted), the law uses d directly (k_a eta = eta / b = d), and the product b u that
an acceleration-unit state needs every step is folded into the constant Ts b. The similarity
diag(1, 1, 1/b) changes neither the poles nor the estimate; `discrete_matrices` is in
acceleration units and the tests scale it.

Discretisations (all hold the torque constant over the sample, as the ZOH on the motor does):

- ``euler``: forward Euler of the continuous ESO; stable only while |1 - Ts/eps| < 1.
- ``zoh``: the predictive discrete ESO on the exact ZOH model of the triple integrator
  (x1, x2, x3 = eta with v held): predict and correct with y[k] into the prior for k+1, gain
  Lp = Phi Lc, so its error poles are the current estimator's: exp(-Ts/eps) for any eps > 0.
  The estimate for sample k uses y up to k-1 (one sample of lag).
- ``current``: the ZOH current estimator of Miklosovic, Radke and Gao (2006): predict with the
  exact discrete model of the triple integrator, then correct with the same sample's y, so the
  law sees no sample of observer lag; the error poles are placed at beta = exp(-Ts/eps).

Why not the exact ZOH of the continuous ESO itself (`discrete_matrices("continuous_zoh", ...)`)?
It is exact only for a staircase y. Its transfer from y to xh3 keeps one zero at z = 1 where the
continuous one has two, so on a moving plant xh3 is biased in proportion to the velocity
(tests/test_observer.py measures it: about -0.04 rad/s^2 per rad/s at eps 0.02, -2.6 at
eps 0.005, Ts 2 ms). Discretising the model and placing the poles in z avoids that.

Each form is described by its derived constants (functions of eps and Ts only, computed at
parameter-set time, never in the step), an `estimate` (what the law uses at sample k) and an
`update` (the stored state for sample k+1).

Innovation limit (not in the paper): every form can clamp its innovation y - xh1 to
[-limit, limit] before the gains act on it, as high-gain observers saturate to stop peaking
(Khalil). The ESO's gains are large (at eps = 0.02 s, Ts = 2 ms one radian of innovation moves d
by about 100 N m, a hundred torque limits), so one corrupt encoder sample would otherwise throw
the perturbation estimate far off for many samples. With the default limit of 0.05 rad the clamp
never acts in the paper's scenarios (tests/test_observer.py), and it makes the innovation's range
provable: the fixed-point step then needs 16-bit products only (codegen.fixed).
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
def constants(form: str, eps, ts, b: float) -> dict[str, ca.SX]:
    """The derived constants of `form` as SX expressions in eps [s] and Ts [s], for input gain b.

    Gains into the third state are divided by b (it is in torque units); ``obs_ts_b`` = Ts b
    turns a torque held over the sample into the velocity it adds.
    """
    _check_form(form)
    if form == "euler":
        o1, o2, o3 = observer_gains(eps)
        return {"obs_ts": ts, "obs_ts_b": ts * b, "obs_ts_o1": ts * o1, "obs_ts_o2": ts * o2,
                "obs_ts_o3_over_b": ts * o3 / b}
    lc = current_gains(eps, ts)
    if form == "current":
        return {"obs_ts_b": ts * b, "obs_half_ts": 0.5 * ts,
                "obs_lc1": lc[0], "obs_lc2": lc[1], "obs_lc3_over_b": lc[2] / b}
    half_ts2 = 0.5 * ts**2
    return {  # Lp = Phi Lc: the predictive gain with the current estimator's error poles
        "obs_ts_b": ts * b,
        "obs_half_ts": 0.5 * ts,
        "obs_lp1": lc[0] + ts * lc[1] + half_ts2 * lc[2],
        "obs_lp2": lc[1] + ts * lc[2],
        "obs_lp3_over_b": lc[2] / b,
    }


def current_gains(eps, ts):
    """Lc of Miklosovic et al. (2006): Phi (I - Lc C) has the triple eigenvalue beta = exp(-Ts/eps)."""
    beta = ca.exp(-ts / eps)
    return (
        1.0 - beta**3,
        1.5 / ts * (1.0 - beta) ** 2 * (1.0 + beta),
        (1.0 - beta) ** 3 / ts**2,
    )


def discrete_matrices(kind: str, eps: float, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, Gv, Gy) of x[k+1] = Phi x[k] + Gv v + Gy y, by scipy.linalg.expm: an independent check.

    kind ``model``: the ZOH model of the triple integrator that ``zoh`` and ``current`` use
    (open loop, Gy = 0). kind ``continuous_zoh``: the exact ZOH of the continuous ESO (inputs
    v and y held over the sample), kept for analysis only. kind ``euler``: forward Euler of the
    continuous ESO. The ZOH integral comes from the exponential of [[A, B], [0, 0]].
    """
    if kind == "euler":
        o = np.array(observer_gains(eps))
        return np.eye(3) + ts * error_matrix(eps), ts * np.array([0.0, 1.0, 0.0]), ts * o
    if kind not in ("model", "continuous_zoh"):
        raise ValueError(f"unknown kind {kind!r}")
    closed = kind == "continuous_zoh"
    a = error_matrix(eps) if closed else np.diag([1.0, 1.0], 1)
    y_input = np.array(observer_gains(eps)) if closed else np.zeros(3)
    aug = np.zeros((5, 5))
    aug[:3, :3] = a
    aug[:3, 3], aug[:3, 4] = [0.0, 1.0, 0.0], y_input
    e = scipy.linalg.expm(aug * ts)
    return e[:3, :3], e[:3, 3], e[:3, 4]


# --------------------------------------------------------------------------- step pieces
def _unnamed(name: str, value):
    return value


def limited_innovation(innovation, limit: float | None, names=_unnamed, name: str = "innovation"):
    """The innovation clamped to [-limit, limit] [rad] (None: as is, the paper's ESO); an
    integer-order clamp on the AVR, two comparisons. names, name: the clamp's stages are named
    <name>_above_lo and <name>_limited (codegen.sx_ops.Names)."""
    if limit is None:
        return innovation
    above_lo = names(f"{name}_above_lo", ca.fmax(innovation, -limit))
    return names(f"{name}_limited", ca.fmin(above_lo, limit))


def estimate(form: str, prior, y, c: dict, limit: float | None = None, names=_unnamed):
    """The state estimate the law uses at sample k, from the stored prior and y[k].

    names : a codegen.sx_ops.Names that gets the quantities computed here (innovation, the
        corrections and the estimate x1..x3); the math is the same without it.
    """
    if form == "current":
        e = limited_innovation(names("innovation", y - prior[0]), limit, names)
        correction = ca.vertcat(c["obs_lc1"], c["obs_lc2"], c["obs_lc3_over_b"]) * e
        xh = prior + correction
        for i in range(3):
            names(f"x{i + 1}_correction", correction[i])
            names(f"x{i + 1}_estimate", xh[i])
        return xh
    return prior


def update(form: str, prior, current_estimate, y, torque, c: dict, limit: float | None = None, names=_unnamed):
    """The stored observer state (x1, x2, d) for sample k+1.

    torque [N m] is u (+ f_nom / b when model-assisted), held over the sample; d = eta / b;
    limit as for `limited_innovation`; names as for `estimate` (here: x1_next ... x3_next and
    what they are built of).
    """
    x1, x2, d = prior[0], prior[1], prior[2]
    if form == "euler":
        # minus the innovation (the clamp is symmetric)
        e = limited_innovation(names("minus_innovation", x1 - y), limit, names, "minus_innovation")
        return _named_next(names, ca.vertcat(
            x1 + c["obs_ts"] * x2 - c["obs_ts_o1"] * e,
            x2 + c["obs_ts_b"] * names("held_torque", d + torque) - c["obs_ts_o2"] * e,
            d - c["obs_ts_o3_over_b"] * e,
        ))
    if form == "zoh":
        e = limited_innovation(names("innovation", y - x1), limit, names)
        x1_pred, x2_pred = _triple_integrator(x1, x2, names("held_torque", d + torque), c, names)
        return _named_next(names, ca.vertcat(
            x1_pred + c["obs_lp1"] * e,
            x2_pred + c["obs_lp2"] * e,
            d + c["obs_lp3_over_b"] * e,
        ))
    x1, x2, d = current_estimate[0], current_estimate[1], current_estimate[2]
    x1_pred, x2_pred = _triple_integrator(x1, x2, names("held_torque", d + torque), c, names)
    return _named_next(names, ca.vertcat(x1_pred, x2_pred, d))


def _named_next(names, state_next):
    for i in range(3):
        names(f"x{i + 1}_next", state_next[i])
    return state_next


def _triple_integrator(x1, x2, total_torque, c: dict, names=_unnamed):
    """Exact ZOH prediction of (x1, x2) over Ts with the acceleration b (d + torque) held.

    x2' = x2 + Ts b (d + torque) and x1' = x1 + Ts x2 + Ts^2/2 b (d + torque), the latter written
    as x1 + Ts/2 (x2 + x2'): the same number, one product fewer (a soft-float multiply is ~150 AVR
    cycles).
    """
    x2_next = x2 + names("x2_increment", c["obs_ts_b"] * total_torque)
    return x1 + names("x1_increment", c["obs_half_ts"] * names("x2_sum", x2 + x2_next)), x2_next


def _check_form(form: str) -> None:
    if form not in DISCRETISATIONS:
        raise ValueError(f"unknown ESO discretisation {form!r}; choose from {', '.join(DISCRETISATIONS)}")
