"""Which parameters a record determines, and the combinations it identifies where it cannot
separate them.

The Fisher information M of the relative deviations delta (the segments' initial states
eliminated) has an eigenvalue near zero for every direction the data cannot see. The rank r is
the number of eigenvalues above RANK_TOL times the largest; the covariance is M's pseudo-inverse
on the other directions. A parameter is identified alone when its own axis lies in the identified
subspace (its component in the null space below ALONE_TOL); otherwise only combinations are.

The combinations reported are physical quantities of the model, not eigenvectors: the input gain
b(p) and the drift f(x, v; p) at a few points (x, v) (position 0 and +-half the record's span,
velocity 0 and +-half its span), taken greedily in that order where their gradients lie in the
identified subspace and add a new direction, until there are r of them. For the lever arm these
are b = 1 / I_o and f(0, 0) = -(m1 r1 - m2 r2) g / I_o: the inertia and the gravity torque. Any
parameter change that leaves the model's acceleration unchanged leaves them unchanged too, so
their "true values" are well defined even when the parameters are not. Where the candidates do
not reach r (a spec whose identified directions show in none of them), eigen-directions of M fill
the rest, written as sums of relative deviations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from kappa.codegen.spec import PlantSpec

RANK_TOL = 1e-9
ALONE_TOL = 1e-4
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Combination:
    """An identified function of the parameters: its value at the fit, 95 % half-width, unit,
    value at the nominal parameters, and `point` (x, v) for drift values (None for b)."""

    name: str
    value: float
    ci95: float
    unit: str
    nominal: float
    point: tuple[float, float] | None = None
    kind: str = "drift"

    def to_json(self) -> dict:
        return {"name": self.name, "kind": self.kind, "value": self.value, "ci95": self.ci95, "unit": self.unit,
                "nominal": self.nominal, "point": list(self.point) if self.point is not None else None}

    def evaluate(self, spec: PlantSpec, values: dict[str, float]) -> float:
        """This combination at other parameter values (a true plant's, for instance)."""
        return quantity(spec, self.kind, self.point, values)


def projected_jacobian(j_params: np.ndarray, j_nuisance: np.ndarray) -> np.ndarray:
    """(I - P) J_p, P the projection onto J_nuisance's columns: the parameters' sensitivities with
    the nuisance variables (delay, the segments' initial states) eliminated."""
    coef, *_ = np.linalg.lstsq(j_nuisance, j_params, rcond=None)
    return j_params - j_nuisance @ coef


def information_split(j_params: np.ndarray, j_nuisance: np.ndarray) -> np.ndarray:
    """J_p^T (I - P) J_p: the Schur complement of J^T J for the parameters (projected_jacobian)."""
    perp = projected_jacobian(j_params, j_nuisance)
    return perp.T @ perp


def quantity(spec: PlantSpec, kind: str, point, values: dict[str, float]) -> float:
    """b(p), or f(x, v; p) at `point`, with `values` replacing nominal parameters."""
    p = ca.DM([values.get(q.name, q.value) for q in spec.physical])
    if kind == "b":
        expr = ca.substitute([spec.input_gain], [spec.physical_symbols], [p])[0]
    else:
        expr = ca.substitute([spec.drift], [spec.position, spec.velocity, spec.physical_symbols],
                             [ca.DM(point[0]), ca.DM(point[1]), p])[0]
    return float(ca.evalf(expr))


def _round2(x: float) -> float:
    if x == 0.0 or not math.isfinite(x):
        return 0.0
    return float(f"{x:.2g}")


def candidates(spec: PlantSpec, record) -> list[tuple[str, str, tuple[float, float] | None]]:
    """(name, kind, point) of the quantities offered as combinations, in order of preference."""
    pos = spec.ranges["position"]
    centre = 0.0 if pos.min <= 0.0 <= pos.max else 0.5 * (pos.min + pos.max)
    x_half = _round2(0.5 * float(np.max(np.abs(record.y - centre))))
    vel = np.diff(record.y) / record.dt
    v_half = _round2(0.5 * float(np.max(np.abs(vel)))) if len(vel) else 0.0
    xs = [centre] + ([centre + x_half, centre - x_half] if x_half else [])
    vs = [0.0] + ([v_half, -v_half] if v_half else [])
    xn, vn = spec.position.name(), spec.velocity.name()
    out = [("b", "b", None)]
    for v in vs:
        for x in xs:
            out.append((f"f({xn}={x:g}, {vn}={v:g})", "drift", (x, v)))
    return out


def identified_combinations(spec: PlantSpec, model, delta_hat: np.ndarray, info: np.ndarray, record,
                            scores: np.ndarray | None = None, info_scale: float = 1.0,
                            jackknife: np.ndarray | None = None):
    """(combinations, rank, covariance of delta, identified-alone flags, variance(gradient)) from
    the information.

    scores: the segments' score vectors J_s^T r_s (one row per segment, projected Jacobian), for
    the segment-clustered sandwich covariance A^+ (sum g_s g_s^T) A^+ S / (S - 1), A = info *
    info_scale; every variance reported is the larger of it and the information's. The residuals
    within a segment are not independent where the model is not exact (torques between frames,
    delay), and the sandwich sees that where J^T J / s^2 cannot; `jackknife`, a delete-one-segment
    covariance of delta, is a third candidate."""
    eigval, eigvec = np.linalg.eigh(0.5 * (info + info.T))
    order = np.argsort(eigval)[::-1]
    eigval, eigvec = eigval[order], eigvec[:, order]
    top = float(eigval[0]) if len(eigval) and eigval[0] > 0 else 0.0
    rank = int(np.sum(eigval > RANK_TOL * top)) if top > 0 else 0
    v_id, v_null = eigvec[:, :rank], eigvec[:, rank:]
    cov = (v_id / eigval[:rank]) @ v_id.T if rank else np.zeros_like(info)
    clustered = np.zeros_like(cov)
    if scores is not None and len(scores) > 1 and rank:
        a_pinv = cov / info_scale
        clustered = a_pinv @ (scores.T @ scores) @ a_pinv * len(scores) / (len(scores) - 1)

    jack = jackknife if jackknife is not None else np.zeros_like(cov)

    def variance(g: np.ndarray) -> float:
        return max(float(g @ cov @ g), float(g @ clustered @ g), float(g @ jack @ g), 0.0)

    alone = [float(np.linalg.norm(v_null[i, :])) < ALONE_TOL for i in range(len(delta_hat))]
    if rank == 0:
        return [], 0, cov, alone, variance

    values = model.values(delta_hat)
    nominal_values = {p.name: p.value for p in spec.physical}
    acc_unit = spec.ranges["acceleration"].unit
    torque_unit = spec.units["torque"]
    chosen: list[np.ndarray] = []
    combos: list[Combination] = []
    delta = model.delta_sym
    p_full = model.p_full(delta)
    for name, kind, point in candidates(spec, record):
        if len(combos) == rank:
            break
        if kind == "b":
            expr = ca.substitute([spec.input_gain], [spec.physical_symbols], [p_full])[0]
        else:
            expr = ca.substitute([spec.drift], [spec.position, spec.velocity, spec.physical_symbols],
                                 [ca.DM(point[0]), ca.DM(point[1]), p_full])[0]
        grad = np.asarray(ca.Function("g", [delta], [ca.jacobian(expr, delta)])(delta_hat)).ravel()
        norm = float(np.linalg.norm(grad))
        if norm == 0.0 or float(np.linalg.norm(v_null.T @ grad)) > ALONE_TOL * norm:
            continue    # constant, or it moves along a direction the data cannot see
        rest = grad.copy()
        for c in chosen:
            rest -= (c @ rest) * c
        if float(np.linalg.norm(rest)) < 1e-3 * norm:
            continue    # nothing new
        chosen.append(rest / np.linalg.norm(rest))
        value = quantity(spec, kind, point, values)
        unit = f"{acc_unit}/({torque_unit})" if kind == "b" else acc_unit
        combos.append(Combination(name, value, Z95 * math.sqrt(variance(grad)), unit,
                                  quantity(spec, kind, point, nominal_values), point, kind))
    k = 0
    while len(combos) < rank:        # eigen-directions for what the model quantities did not cover
        vec = eigvec[:, k]
        k += 1
        rest = vec.copy()
        for c in chosen:
            rest -= (c @ rest) * c
        if float(np.linalg.norm(rest)) < 1e-3:
            continue
        chosen.append(rest / np.linalg.norm(rest))
        terms = " + ".join(f"{vec[i]:.3g} d{n}" for i, n in enumerate(model.names) if abs(vec[i]) > 1e-3)
        combos.append(Combination(f"direction {k}: {terms} (d = relative deviation)", float(vec @ delta_hat),
                                  Z95 / math.sqrt(eigval[k - 1]), "", 0.0, None, "direction"))
    return combos, rank, cov, alone, variance
