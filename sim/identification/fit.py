"""Fit a spec's physical parameters to a closed-loop record: simulation error, CasADi + ipopt.

The record is cut into segments (`Record.segments`, 0.5 s by default). Each segment is simulated
from its own initial state (position and velocity are decision variables, as in multiple shooting
without the continuity constraints: segments are separate experiments) with the recorded torque,
RK4 at the board's control period; the residual is simulated minus measured angle at every frame.
Closed-loop data from a gravity-loaded plant cannot be simulated open loop over the whole record
(a small error in the gravity torque runs away in seconds); over half a second it can, and the
free initial states keep one segment's error out of the next.

The board applies a torque some time after it sampled the angle (the step's computation, and on
the emulated board the plant's lockstep period); that delay, at most MAX_LAG of a control period,
is fitted with the initial states as a nuisance variable (estimate_delay, on by default): left
out, the lever arm's inertia came out 0.7 % high on the emulated board, six times its interval.

The parameters are fitted as relative deviations from their nominal values, p = p_nom (1 + delta),
with a weak prior delta ~ N(0, prior_std^2) (100 % by default). Where the data determines a
direction of delta the prior is negligible (its weight is below 1e-4 of the data's); where it
does not (the lever arm's masses and lengths beyond the inertia and the gravity torque) the prior
keeps the values at the point of the identified set nearest the nominal one. The covariance is
the data's alone: Fisher information J^T J / s^2 from the residual Jacobian, the nuisance
variables (delay, the segments' initial states) eliminated (Schur complement), s^2 the residual variance, inflated by
(1 + rho) / (1 - rho) for the residuals' lag-one autocorrelation rho (encoder quantisation and
model error are not white); `identifiability` reads the identified directions from it. Every
variance reported is the largest of that, a segment-clustered sandwich and a delete-one-segment
jackknife (`_jackknife`): the record's errors are not independent where the model is not exact.

Validation: the last `validation_share` of the segments is held out; the identified model is
simulated over each of them from an initial state fitted to that segment (parameters fixed), and
the fit is 100 (1 - |y - y_sim| / |y - mean(y)|) percent (the NRMSE convention of MATLAB's
`compare`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from kappa.codegen.spec import PlantSpec
from kappa.sim.identification.identifiability import (RANK_TOL, Combination, identified_combinations,
                                                      information_split, projected_jacobian)
from kappa.sim.identification.record import IdentificationError, Record, Segment

Z95 = 1.959963984540054
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: the largest input delay the fit considers, as a share of the board's control period
MAX_LAG = 0.95


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted physical parameter. ci95: half-width of the 95 % interval, or None when the data
    does not determine this parameter alone (it is then part of an identified combination)."""

    name: str
    unit: str
    nominal: float
    value: float
    ci95: float | None

    @property
    def identified(self) -> bool:
        return self.ci95 is not None


@dataclass
class Validation:
    fit_percent: float
    segments: int
    duration_s: float
    t: np.ndarray = field(repr=False)
    measured: np.ndarray = field(repr=False)
    simulated: np.ndarray = field(repr=False)


@dataclass
class FitResult:
    """What `fit_parameters` found; `spec` is the spec with the fitted values as nominal."""

    spec: PlantSpec
    estimates: list[ParameterEstimate]
    combinations: list[Combination]
    rank: int
    residual_std: float
    inflation: float
    status: str
    iterations: int
    frames: int
    segments: int
    validation: Validation
    covariance: np.ndarray = field(repr=False)   # [parameter units], the data's (pseudo-inverse)
    notes: list[str] = field(default_factory=list)
    input_delay_s: float = 0.0

    def values(self) -> dict[str, float]:
        return {e.name: e.value for e in self.estimates}

    def estimate(self, name: str) -> ParameterEstimate:
        return next(e for e in self.estimates if e.name == name)

    def unidentified(self) -> list[str]:
        return [e.name for e in self.estimates if not e.identified]

    def to_json(self) -> dict:
        return {
            "spec": self.spec.name,
            "parameters": {e.name: {"value": e.value, "ci95": e.ci95, "nominal": e.nominal, "unit": e.unit,
                                    "identified": e.identified} for e in self.estimates},
            "identified_combinations": [c.to_json() for c in self.combinations],
            "rank": self.rank,
            "unidentified": self.unidentified(),
            "residual_std": self.residual_std,
            "residual_inflation": self.inflation,
            "solver": {"status": self.status, "iterations": self.iterations},
            "input_delay_s": self.input_delay_s,
            "frames": self.frames,
            "segments": self.segments,
            "validation": {"fit_percent": self.validation.fit_percent, "segments": self.validation.segments,
                           "duration_s": self.validation.duration_s},
            "notes": list(self.notes),
        }


class SegmentModel:
    """The spec's ODE with chosen parameters as relative deviations, integrated over frames.

    step(x[2], u0, u1, v0, v1, delta) -> x one frame later: `substeps` RK4 steps; in substep j the
    board's torque is u0 + j / substeps (u1 - u0) (the torques between two frames, interpolated),
    and with a back-EMF gain K the arm gets that plus K (vhat_j - v), vhat_j interpolated alike
    from v0, v1 (see kappa.sim.identification.record)."""

    def __init__(self, spec: PlantSpec, names: list[str], dt: float, substeps: int, backemf_gain: float = 0.0,
                 with_delay: bool = True, max_step_s: float = 0.002) -> None:
        self.spec = spec
        self.names = list(names)
        self.backemf_gain = float(backemf_gain)
        nominal = {p.name: p.value for p in spec.physical}
        self.scale = np.array([abs(nominal[n]) if nominal[n] != 0.0 else 1.0 for n in names])
        self.offset = np.array([nominal[n] if nominal[n] != 0.0 else 0.0 for n in names])
        delta = ca.SX.sym("delta", len(names))
        index = {n: i for i, n in enumerate(names)}
        p_full = ca.vertcat(*[self.offset[index[p.name]] + self.scale[index[p.name]] * delta[index[p.name]]
                              if p.name in index else ca.SX(p.value) for p in spec.physical])
        x = ca.SX.sym("x", 2)
        u = ca.SX.sym("u")
        torque = u - self.backemf_gain * x[1]
        accel = ca.substitute([spec.acceleration], [spec.position, spec.velocity, spec.torque, spec.physical_symbols],
                              [x[0], x[1], torque, p_full])[0]
        rhs = ca.Function("rhs", [x, u, delta], [ca.vertcat(x[1], accel)])
        u0, u1, v0, v1 = (ca.SX.sym(n) for n in ("u0", "u1", "v0", "v1"))
        period = dt / substeps
        self.period = period
        lag = ca.SX.sym("lag")        # the input delay as a share of the board's period, in [0, 1)

        def held(j: int) -> ca.SX:   # what the board applies in its period j of the frame
            return u0 + (j / substeps) * (u1 - u0) + self.backemf_gain * (v0 + (j / substeps) * (v1 - v0))

        steps = max(1, math.ceil(period / max_step_s - 1e-9))

        def rk4(xs: ca.SX, uj: ca.SX, span) -> ca.SX:
            h = span / steps
            for _ in range(steps):
                k1 = rhs(xs, uj, delta)
                k2 = rhs(xs + h / 2 * k1, uj, delta)
                k3 = rhs(xs + h / 2 * k2, uj, delta)
                k4 = rhs(xs + h * k3, uj, delta)
                xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            return xs

        xs = x
        for j in range(substeps):
            if with_delay:
                xs = rk4(xs, held(j - 1), lag * period)      # the previous torque until the new one is written
                xs = rk4(xs, held(j), (1 - lag) * period)
            else:
                xs = rk4(xs, held(j), period)
        self.step = ca.Function("frame", [x, u0, u1, v0, v1, delta, lag], [xs])
        self.delta_sym = delta
        self.p_full = ca.Function("p_full", [delta], [p_full])
        self._accum: dict[int, ca.Function] = {}

    def values(self, delta: np.ndarray) -> dict[str, float]:
        return {n: float(self.offset[i] + self.scale[i] * delta[i]) for i, n in enumerate(self.names)}

    def to_delta(self, values: dict[str, float]) -> np.ndarray:
        return np.array([(values[n] - self.offset[i]) / self.scale[i] for i, n in enumerate(self.names)])

    def trajectory(self, n: int) -> ca.Function:
        """(x0[2], u0, u1, v0, v1 [1 x n each], delta[n_p x n], lag[1 x n]) -> x at the n following
        frames [2 x n]."""
        if n not in self._accum:
            self._accum[n] = self.step.mapaccum(f"frames{n}", n)
        return self._accum[n]

    def positions(self, x0: ca.MX, segment: Segment, delta: ca.MX, lag) -> ca.MX:
        """Simulated angles at the segment's frames (the first is x0's), as a column."""
        n = len(segment.y) - 1
        u = segment.u
        v = segment.vhat if segment.vhat is not None and self.backemf_gain else np.zeros_like(u)
        xs = self.trajectory(n)(x0, ca.DM(u[:-1]).T, ca.DM(u[1:]).T, ca.DM(v[:-1]).T, ca.DM(v[1:]).T,
                                ca.repmat(delta, 1, n), ca.repmat(lag, 1, n))
        return ca.vertcat(x0[0], xs[0, :].T)


def initial_state(segment: Segment, dt: float) -> list[float]:
    """Position and a finite-difference velocity at the segment's start (the solver's guess)."""
    k = min(5, len(segment.y) - 1)
    return [float(segment.y[0]), float((segment.y[k] - segment.y[0]) / (k * dt))]


def _noise_scale(record: Record) -> float:
    """Residual scale for the cost: the encoder step's uniform noise, or the angle's second
    differences (white-noise estimate) where the resolution is unknown."""
    if record.resolution:
        return record.resolution / math.sqrt(12.0)
    d2 = np.diff(record.y, 2)
    return max(float(np.std(d2)) / math.sqrt(6.0), 1e-6)


def fit_parameters(spec: PlantSpec, record: Record, names: list[str] | None = None, segment_s: float = 0.5,
                   validation_share: float = 0.25, prior_std: float = 1.0, max_iter: int = 200,
                   estimate_delay: bool = True, max_step_s: float = 0.002) -> FitResult:
    """Fit `names` (default: every physical parameter) of `spec` to `record`; see the module doc.

    Raises IdentificationError for bad data (Record.check), a fit that does not converge, or an
    information matrix that determines nothing."""
    known = [p.name for p in spec.physical]
    names = list(known if names is None else names)
    unknown = [n for n in names if n not in known]
    if unknown or not names or len(set(names)) != len(names):
        raise IdentificationError(f"parameters to fit {names}: each must be one of {', '.join(known)}, once")
    segments = record.check(segment_s)
    n_val = max(1, int(round(validation_share * len(segments))))
    train, held_out = segments[:-n_val], segments[-n_val:]
    gain = record.backemf_gain if record.velocity_estimate is not None else 0.0
    model = SegmentModel(spec, names, record.dt, max(1, record.substeps), gain, estimate_delay, max_step_s)
    sigma0 = _noise_scale(record)
    n_p = len(names)

    delta = ca.MX.sym("delta", n_p)
    x0s = [ca.MX.sym(f"x0_{i}", 2) for i in range(len(train))]
    lag = ca.MX.sym("lag")
    parts = [(model.positions(x0, seg, delta, lag) - ca.DM(seg.y)) / sigma0 for x0, seg in zip(x0s, train)]
    sizes = [int(p.numel()) for p in parts]
    # the nuisance variables: the input delay (a share of the board's period) and the initial states
    residual = ca.Function("residual", [ca.vertcat(delta, lag, *x0s)], [ca.vertcat(*parts)]).expand()  # SX: fast
    lower = np.where(model.offset != 0.0, -0.95, -np.inf)     # a parameter keeps its sign
    lag_max = MAX_LAG if estimate_delay else 0.0
    nuisance_bounds = (np.concatenate([[0.0], np.full(2 * len(train), -np.inf)]),
                       np.concatenate([[lag_max], np.full(2 * len(train), np.inf)]))
    problem = _LeastSquares(residual, n_p, lower, np.full(n_p, 20.0), prior_std, max_iter, nuisance_bounds)
    x0_guess = np.concatenate([[0.5 * lag_max]] + [initial_state(seg, record.dt) for seg in train])

    # stage 1: the segments' initial states at the nominal parameters, and the directions of
    # delta the data can see there; stage 2: the fit along those directions only (the others
    # stay at the nominal values, and the problem stays well posed)
    _, x0_nominal, _, _ = problem.solve(np.eye(n_p), np.concatenate([np.zeros(n_p), x0_guess]))
    r0, j0 = problem.evaluate(np.concatenate([np.zeros(n_p), x0_nominal]))
    info0 = information_split(j0[:, :n_p], j0[:, n_p:])
    basis, hidden = _visible_directions(info0)
    if basis.shape[1] == 0:
        raise IdentificationError("the covariance is singular: the record determines none of the parameters"
                                  f" {', '.join(names)} (no excitation they act on)")
    delta_hat, x0_hat, status, iterations = problem.solve(hidden.T, np.concatenate([np.zeros(n_p), x0_nominal]))
    delay_s = float(x0_hat[0]) * model.period
    if status not in CONVERGED:
        raise IdentificationError(f"the fit did not converge: ipopt says {status} after {iterations} iterations"
                                  " (check the record, or fit fewer parameters)")
    r_val, j_val = problem.evaluate(np.concatenate([delta_hat, x0_hat]))
    n_res, n_w = j_val.shape
    dof = max(1, n_res - basis.shape[1] - 2 * len(train) - (1 if estimate_delay else 0))
    s2 = float(r_val @ r_val) / dof
    rho = _lag_one(sizes, r_val)
    inflation = (1 + rho) / (1 - rho) if rho > 0 else 1.0
    perp = projected_jacobian(j_val[:, :n_p], j_val[:, n_p:])
    info_delta = perp.T @ perp / (s2 * inflation)
    bounds = np.cumsum([0] + sizes)
    scores = np.array([perp[a:b].T @ r_val[a:b] for a, b in zip(bounds[:-1], bounds[1:])])
    if not np.all(np.isfinite(info_delta)):
        raise IdentificationError("the covariance is not finite: the fit's Jacobian holds NaN or infinity")
    values = model.values(delta_hat)
    identified_spec = spec.with_physical(values)
    jackknife = _jackknife(problem, hidden.T, np.concatenate([delta_hat, x0_hat]), sizes, n_p)
    combos, rank, cov_delta, alone, variance = identified_combinations(spec, model, delta_hat, info_delta, record,
                                                                       scores, s2 * inflation, jackknife)
    if rank == 0:
        raise IdentificationError("the covariance is singular: the record determines none of the parameters"
                                  f" {', '.join(names)} (no excitation they act on)")
    cov = cov_delta * np.outer(model.scale, model.scale)
    nominal = {p.name: p.value for p in spec.physical}
    units = {p.name: p.unit for p in spec.physical}
    estimates = [ParameterEstimate(n, units[n], nominal[n], values[n],
                                   Z95 * model.scale[i] * math.sqrt(variance(np.eye(n_p)[i])) if alone[i] else None)
                 for i, n in enumerate(names)]
    notes = []
    missing = [e.name for e in estimates if not e.identified]
    if missing:
        notes.append(f"not identifiable one by one from this record: {', '.join(missing)}; their values are the"
                     f" point nearest the nominal ones (prior {100 * prior_std:g} % relative) that reproduces the"
                     " identified combinations")
    validation = _validate(model, delta_hat, float(x0_hat[0]), held_out, record.dt, sigma0)
    return FitResult(identified_spec, estimates, combos, rank, math.sqrt(s2) * sigma0, inflation, status,
                     iterations, n_res, len(train), validation, cov, notes, delay_s)


def _jackknife(problem: "_LeastSquares", held: np.ndarray, w_hat: np.ndarray, sizes: list[int], n_p: int):
    """Delete-one-segment jackknife covariance of delta, (S - 1) / S sum (d_s - mean)(d_s - mean)^T:
    each training segment left out in turn (its residuals weighted 0, its initial state held),
    the rest refitted from the estimate. It sees what the information cannot: errors correlated
    within a segment, and an estimate that rests on a few segments (friction at the reversals).
    None when fewer than 3 segments or a refit does not converge."""
    if len(sizes) < 3:
        return None
    bounds = np.cumsum([0] + sizes)
    n_w = len(w_hat)
    estimates = []
    for s, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        weight = np.ones(bounds[-1])
        weight[a:b] = 0.0
        fixed = np.zeros(n_w, dtype=bool)
        first = n_p + 1 + 2 * s              # delta, lag, then two initial-state values a segment
        fixed[first:first + 2] = True
        delta, _, status, _ = problem.solve(held, w_hat, weight, fixed)
        if status not in CONVERGED:
            return None
        estimates.append(delta)
    d = np.array(estimates)
    dev = d - d.mean(axis=0)
    return dev.T @ dev * (len(d) - 1) / len(d)


def _lag_one(sizes: list[int], r_val: np.ndarray) -> float:
    """Lag-one autocorrelation of the residuals within segments (capped at 0.95)."""
    num = den = 0.0
    i = 0
    for n in sizes:
        seg = r_val[i:i + n] - np.mean(r_val[i:i + n])
        num += float(seg[1:] @ seg[:-1])
        den += float(seg @ seg)
        i += n
    return min(num / den, 0.95) if den > 0 else 0.0


def _visible_directions(info: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(visible, hidden): orthonormal eigenvectors of the information with eigenvalues above
    RANK_TOL of the largest, and the others, as columns."""
    n = len(info)
    eigval, eigvec = np.linalg.eigh(0.5 * (info + info.T))
    order = np.argsort(eigval)[::-1]
    eigval, eigvec = eigval[order], eigvec[:, order]
    if not n or eigval[0] <= 0 or not np.all(np.isfinite(eigval)):
        return np.zeros((n, 0)), np.eye(n)
    rank = int(np.sum(eigval > RANK_TOL * eigval[0]))
    return eigvec[:, :rank], eigvec[:, rank:]


class _LeastSquares:
    """min 1/2 |r(delta, nuisance)|^2 + 1/2 |delta|^2 / prior_std^2 subject to C delta = 0 for the
    rows of C given (the directions held at the nominal values), with ipopt on the Gauss-Newton
    Hessian (J^T J plus the prior): the residuals are small at the optimum, and it is positive
    semi-definite where the exact Hessian need not be. One solver serves every stage (C is a
    parameter of the NLP); residual and Jacobian are compiled SX functions called from MX."""

    def __init__(self, residual: ca.Function, n_p: int, lower: np.ndarray, upper: np.ndarray, prior_std: float,
                 max_iter: int, nuisance_bounds: tuple[np.ndarray, np.ndarray]) -> None:
        self.residual, self.n_p = residual, n_p
        self.lower, self.upper = lower, upper
        self.nuisance_bounds = nuisance_bounds
        n_w = residual.size1_in(0)
        ws = ca.SX.sym("w", n_w)
        rw = residual(ws)
        jw = ca.jacobian(rw, ws)
        self._jac = ca.Function("residual_jacobian", [ws], [rw, jw])
        self.n_res = residual.size1_out(0)
        w = ca.MX.sym("w", n_w)
        c = ca.MX.sym("c", n_p, n_p)
        weight = ca.MX.sym("weight", self.n_res)      # 1 per residual; 0 leaves a segment out (jackknife)
        par = ca.vertcat(ca.vec(c), weight)
        r = weight * residual(w)
        j = ca.diag(weight) @ self._jac(w)[1]
        prior = np.concatenate([np.full(n_p, 1.0 / prior_std**2), np.zeros(n_w - n_p)])
        cost = 0.5 * ca.sumsqr(r) + 0.5 * ca.sumsqr(w[:n_p]) / prior_std**2
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_p)
        hess = ca.Function("hess_gn", [w, par, lam_f, lam_g], [ca.triu(lam_f * (j.T @ j + ca.diag(ca.DM(prior))))])
        self.solver = ca.nlpsol("identify", "ipopt", {"x": w, "p": par, "f": cost, "g": c @ w[:n_p]},
                                {"print_time": False, "hess_lag": hess,
                                 "ipopt": {"print_level": int(os.environ.get("KAPPA_IPOPT_PRINT", 0)), "sb": "yes",
                                           "max_iter": max_iter, "tol": 1e-9, "acceptable_tol": 1e-6}})

    def evaluate(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, j = self._jac(w)
        return np.asarray(r).ravel(), np.asarray(j)

    def solve(self, held: np.ndarray, w0: np.ndarray, weight: np.ndarray | None = None,
              fixed: np.ndarray | None = None):
        """(delta, nuisance, ipopt status, iterations) with delta held at 0 along the rows of `held`
        (none: every direction free; the identity: all held); `weight` per residual (default 1),
        `fixed`: variables (a mask over w) kept at their w0 values."""
        c = np.zeros((self.n_p, self.n_p))
        c[:len(held)] = held
        free = np.arange(self.n_p) >= len(held)
        lbg = np.where(free, -np.inf, 0.0)
        ubg = np.where(free, np.inf, 0.0)
        lbx = np.concatenate([self.lower, self.nuisance_bounds[0]])
        ubx = np.concatenate([self.upper, self.nuisance_bounds[1]])
        if fixed is not None:
            lbx, ubx = np.where(fixed, w0, lbx), np.where(fixed, w0, ubx)
        weight = np.ones(self.n_res) if weight is None else weight
        try:
            sol = self.solver(x0=w0, p=np.concatenate([c.ravel(order="F"), weight]), lbx=lbx, ubx=ubx, lbg=lbg,
                              ubg=ubg)
        except RuntimeError as exc:   # a NaN in the model at the guess, for instance
            raise IdentificationError(f"the fit failed: {' '.join(str(exc).split())[:200]}") from None
        stats = self.solver.stats()
        out = np.asarray(sol["x"]).ravel()
        return out[:self.n_p], out[self.n_p:], str(stats.get("return_status", "unknown")), \
            int(stats.get("iter_count", -1))


def _validate(model: SegmentModel, delta_hat: np.ndarray, lag: float, segments: list[Segment], dt: float,
              sigma0: float) -> Validation:
    """Held-out segments simulated with the identified parameters from initial states fitted to each
    (two unknowns a segment, parameters fixed: a few Gauss-Newton steps on the compiled Jacobian)."""
    measured_parts, simulated_parts, times = [], [], []
    x0 = ca.SX.sym("x0", 2)
    for seg in segments:
        sim = ca.Function("segment", [x0], [model.positions(x0, seg, ca.DM(delta_hat), lag)]).expand()
        xs = ca.SX.sym("x", 2)
        fj = ca.Function("segment_jacobian", [xs], [sim(xs), ca.jacobian(sim(xs), xs)])
        state = np.array(initial_state(seg, dt))
        for _ in range(20):
            y_sim, jac = (np.asarray(v) for v in fj(state))
            step, *_ = np.linalg.lstsq(jac, seg.y - y_sim.ravel(), rcond=None)
            state = state + step
            if np.linalg.norm(step) < 1e-12 * (1 + np.linalg.norm(state)):
                break
        measured_parts.append(seg.y)
        simulated_parts.append(np.asarray(sim(state)).ravel())
        times.append(seg.t0 + dt * np.arange(len(seg.y)))
    measured, simulated, t = (np.concatenate(p) for p in (measured_parts, simulated_parts, times))
    spread = float(np.linalg.norm(measured - np.mean(measured)))
    fit = 100.0 * (1.0 - float(np.linalg.norm(measured - simulated)) / spread) if spread > 0 else float("nan")
    return Validation(fit, len(segments), float(sum(dt * (len(s.y) - 1) for s in segments)), t, measured, simulated)
