"""Nonlinear MPC baseline of the paper's appendix 1, built once as a CasADi `nlpsol`.

Problem solved at every sample t (single shooting, moves u_0 .. u_{Nc-1}, u_k = u_{Nc-1} for
k >= Nc, i.e. the last move is held to the end of the prediction horizon N):

    min_u   sum_{k=1..N} q (x1_k - r(t + k Ts))^2  +  sum_{k=0..N-1} w_u u_k^2
    s.t.    x_{k+1} = RK4(x_k, u_k; model, Ts),   x_0 = (angle, gyro) measured,
            max(U_min, -limit) <= u_k <= min(U_max, limit)

The model is the spec's ODE (d = 0) with nominal physical values unless `model` gives others.
Weights, chosen for a fair comparison with the closed form: q = 1 [1/rad^2] and
w_u = w + 1e-6 [1/(N m)^2], where w = tunable "control_weight" is the w of the closed form's
J = 1/2 e(t+h)^2 + 1/2 w u^2 (both costs have one u^2 weight per tracking term, so the ratio is
the same; the common factor 1/2 is dropped). With the default w = 0 both controllers minimise
predicted tracking error only, and the torque is limited only by the bound; the 1e-6 only
conditions the Hessian in the directions the tracked angles barely see, and is about 1e-4 of the
tracking terms (a 0.1 N m move held over the horizon shifts x1_N by about 2e-2 rad on the lever
arm at Ts = 10 ms).

The NLP is handed to the solver divided by (b_nom Ts^2)^2 (same minimiser, Hessian of order 1:
unscaled, ipopt's tolerances stop it up to 1e-3 N m from the optimum at Ts = 10 ms).

What "fair" does and does not buy (lever arm, Ts = 10 ms, measured): with w = 0 the NMPC is far
stiffer than the closed form with h = 0.2 s: linearised on the double integrator its closed-loop
natural frequency is about 210 rad/s against sqrt(2)/h = 7 rad/s, because its horizon
N Ts = 0.1 s tracks every sample instead of one point h ahead. With exact sensors (figs 5-6) that
costs nothing; with the 0.3 deg encoder and a 50 Hz gyro it chatters (total variation of u about
67 N m/s against 4.7 for the ESO law on the periodic path). `input_weight=1e-3` brings that to
about 5 N m/s; matching the natural frequency would need w_u ~ 0.2 and leaves the loop poorly
damped (short horizon), so the default stays the J-equivalent weight.

Only the first move is applied. The previous solution, shifted by one sample (last move
repeated), warm-starts the primal variables, and the bound multipliers likewise, for both
"ipopt" and "sqpmethod" (with qrqp as QP solver). Wall-clock time of every solver call is kept in
`solve_time_s` for the run-time benchmark; `failures` counts calls the solver did not report as
converged (with sqpmethod mostly "Search_Direction_Becomes_Too_Small", i.e. stalled at the
optimum within rounding; the returned moves are used either way).
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from kappa.codegen.spec import PlantSpec
from kappa.sim.baselines.model_law import torque_window
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample
from kappa.sim.references import Reference

SOLVERS = ("sqpmethod", "ipopt")

#: Samples of reference preview evaluated per `reference.evaluate` call.
PREVIEW_BLOCK = 500

#: Always-present part of the u^2 weight [1/(N m)^2]: conditioning, not a tuning knob.
INPUT_REGULARISATION = 1e-6


def physical_values(spec: PlantSpec, model: str | dict[str, float]) -> list[float]:
    """The model's physical parameter vector: nominal, with any given values by name."""
    if isinstance(model, str):
        if model != "nominal":
            raise ValueError(f"model {model!r}: use 'nominal' or a dict of physical values")
        return list(spec.physical_nominal)
    known = [p.name for p in spec.physical]
    unknown = sorted(set(model) - set(known))
    if unknown:
        raise ValueError(f"model: unknown physical parameters {unknown}; known: {known}")
    return [float(model.get(p.name, p.value)) for p in spec.physical]


def rk4_model(spec: PlantSpec, parameters: list[float], sample_time: float) -> ca.Function:
    """x[k+1] = F(x[k], u[k]): one RK4 step of the spec's ODE over Ts with d = 0, u held."""
    plant = spec.plant_function()
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    p = ca.DM(parameters)

    def f(state):
        return plant(state, u, 0.0, p)

    k1 = f(x)
    k2 = f(x + 0.5 * sample_time * k1)
    k3 = f(x + 0.5 * sample_time * k2)
    k4 = f(x + sample_time * k3)
    x_next = x + sample_time / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(f"{spec.name}_rk4", [x, u], [x_next], ["x", "u"], ["x_next"])


def solver_options(solver: str) -> dict:
    """Silent options with warm start for the two supported solvers."""
    if solver == "ipopt":
        return {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            # warm start from the shifted solution: start near the barrier's end (mu_init) and
            # do not push the warm start off the active bounds (3 iterations median, cold 5)
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": 1e-5,
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
        }
    if solver == "sqpmethod":
        return {
            "qpsol": "qrqp",
            "qpsol_options": {
                "print_iter": False,
                "print_header": False,
                "print_info": False,
                "error_on_fail": False,
            },
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
        }
    raise ValueError(f"solver {solver!r}: choose from {', '.join(SOLVERS)}")


class NMPC:
    """Receding-horizon NMPC with full-state feedback (angle, gyro rate), as in appendix 1."""

    def __init__(
        self,
        spec: PlantSpec,
        reference: Reference,
        tunables: dict[str, float] | None = None,
        sample_time: float | None = None,
        horizon: int = 10,
        control_horizon: int = 5,
        solver: str = "sqpmethod",
        model: str | dict[str, float] = "nominal",
        tracking_weight: float = 1.0,
        input_weight: float | None = None,
        label: str | None = None,
    ) -> None:
        if not 1 <= control_horizon <= horizon:
            raise ValueError(f"need 1 <= control_horizon ({control_horizon}) <= horizon ({horizon})")
        self.spec = spec.validate()
        self.reference = reference
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = float(sample_time if sample_time is not None else self.tunables["sample_time"])
        self.horizon = int(horizon)
        self.control_horizon = int(control_horizon)
        self.solver_name = solver
        self.tracking_weight = float(tracking_weight)
        self.input_weight = float(
            input_weight if input_weight is not None else self.tunables["control_weight"] + INPUT_REGULARISATION
        )
        self.u_lo, self.u_hi = torque_window(spec, self.tunables["torque_limit"])
        self.label = label or f"nmpc-{solver}"
        self.reports_kappa = False
        # (b Ts^2)^2 [rad^2/(N m)^2]: one sample's angle response to 1 N m, squared. Dividing the
        # cost by it leaves the minimiser unchanged and gives the solvers a Hessian of order 1
        # (unscaled it is ~1e-5 at Ts = 10 ms and ipopt stops ~1e-3 N m short of the optimum).
        self.cost_scale = (spec.b_nominal * self.sample_time**2) ** 2
        self._preview_offsets = np.arange(1, self.horizon + 1) * self.sample_time
        self.model = rk4_model(spec, physical_values(spec, model), self.sample_time)
        self._solver = self._build(solver_options(solver))
        self.solve_time_s: list[float] = []
        self.failures = 0
        self.last_success, self.last_iterations = True, 0
        self._reset_warm_start()

    # ----------------------------------------------------------------- problem
    def _build(self, options: dict) -> ca.Function:
        moves = ca.SX.sym("u", self.control_horizon)
        x0 = ca.SX.sym("x0", 2)
        preview = ca.SX.sym("r", self.horizon)
        x, cost = x0, 0
        for k in range(self.horizon):
            u = moves[min(k, self.control_horizon - 1)]
            cost += self.input_weight * u**2
            x = self.model(x, u)
            cost += self.tracking_weight * (x[0] - preview[k]) ** 2
        nlp = {"x": moves, "p": ca.vertcat(x0, preview), "f": cost / self.cost_scale}
        return ca.nlpsol(f"{self.spec.name}_nmpc", self.solver_name, nlp, options)

    def _reset_warm_start(self) -> None:
        self._moves = np.zeros(self.control_horizon)
        self._lam_x = np.zeros(self.control_horizon)
        self._block_t0, self._block = math.nan, np.zeros(0)

    @staticmethod
    def _shift(values: np.ndarray) -> np.ndarray:
        return np.append(values[1:], values[-1])

    def preview(self, t: float) -> np.ndarray:
        """r(t + k Ts) for k = 1..N [rad]: the reference the horizon tracks.

        Evaluated by blocks of PREVIEW_BLOCK samples with one vectorised `reference.evaluate`
        call and sliced while t stays on that block's sample grid: N separate `sample` calls
        cost about 3x the sqpmethod solve itself, a cost a real implementation would not pay.
        """
        evaluate = getattr(self.reference, "evaluate", None)
        if evaluate is None:
            return np.array([self.reference.sample(t + dt).r for dt in self._preview_offsets])
        offset = (t - self._block_t0) / self.sample_time
        i = round(offset) if math.isfinite(offset) else -1
        if not (0 <= i <= PREVIEW_BLOCK and abs(offset - i) < 1e-6):
            times = t + np.arange(1, PREVIEW_BLOCK + self.horizon + 1) * self.sample_time
            self._block = np.asarray(evaluate(times)[0], dtype=float).ravel()
            self._block_t0, i = t, 0
        return self._block[i : i + self.horizon]

    def solve(self, t: float, state: tuple[float, float]) -> np.ndarray:
        """The optimal moves [N m] from state (x1 [rad], x2 [rad/s]) at time t [s]; warm-started."""
        params = np.concatenate([np.asarray(state, dtype=float), self.preview(t)])
        start = time.perf_counter()
        sol = self._solver(
            x0=self._moves, p=params, lbx=self.u_lo, ubx=self.u_hi, lam_x0=self._lam_x
        )
        self.solve_time_s.append(time.perf_counter() - start)
        stats = self._solver.stats()
        self.last_success = bool(stats.get("success", False))
        self.last_iterations = int(stats.get("iter_count", -1))
        if not self.last_success:
            self.failures += 1
        moves = np.array(sol["x"]).ravel()
        self._moves = self._shift(np.clip(moves, self.u_lo, self.u_hi))
        self._lam_x = self._shift(np.array(sol["lam_x"]).ravel())
        return moves

    # ----------------------------------------------------------------- SampledController
    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self._reset_warm_start()
        self.solve_time_s = []
        self.failures = 0

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        """First optimal move at measurement.t; the preview comes from the constructor's
        reference (the sample passed here is its value at t and is not needed)."""
        if measurement.gyro is None:
            raise ValueError("NMPC uses full-state feedback: the measurement must carry a gyro rate")
        moves = self.solve(measurement.t, (measurement.position, measurement.gyro))
        demand = float(moves[0])
        torque = min(max(demand, self.u_lo), self.u_hi)
        return ControlOutput(
            torque=torque,
            kappa=1.0,
            extras={
                "u_demand": demand,
                "solve_time_s": self.solve_time_s[-1],
                "solver_success": float(self.last_success),
                "solver_iterations": float(self.last_iterations),
            },
        )

    def solve_time_summary(self) -> dict[str, float]:
        """Per-step solver wall time [s] of the run so far: count, median, mean, p95, max."""
        times = np.asarray(self.solve_time_s)
        if times.size == 0:
            return {"count": 0, "median": float("nan"), "mean": float("nan"), "p95": float("nan"), "max": float("nan")}
        return {
            "count": int(times.size),
            "median": float(np.median(times)),
            "mean": float(times.mean()),
            "p95": float(np.percentile(times, 95)),
            "max": float(times.max()),
        }
