"""The controller as CasADi Functions built from a spec: the very Functions the generator emits.

One control step, from one measurement, is

    estimate = ESO estimate (x1, x2, d) from the stored prior and y (eq. 41, per discretisation)
    eta / b  = d (+ f_nom(y, v) / b when model-assisted)           (d = xh3 / b, in N m)
    u_unc    = eq. 12 with e = y - r, x2 = gyro or xh2:
               -(k_e e + k_v (x2 - r') + eta / b - k_a r'')
    u        = clamp(kappa_w u_unc, u_lo, u_hi)                    (eq. 10-11, 21)
    kappa    = u / u_unc                                           (eq. 22)
    prior'   = ESO update with the torque u (+ f_nom / b)

Everything that depends only on tunables (gains of h, eps, Ts, w and the limit) is a separate
`derived` Function, evaluated when a parameter changes, never inside `step`.

The step's key quantities are named as they are built (innovation, x1_estimate ..., eta_over_b,
tracking_error, u_unc, u_weighted, the clamp's stages u_above_lo and u_constrained, held_torque,
x1_next ...; codegen.sx_ops.Names): `named_step` is `step` with those names marked, which the C
back ends walk, so the generated C says what each value is. The names change no operation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from kappa.codegen import control_law, model_check, observer, sx_ops
from kappa.codegen.errors import SpecError
from kappa.codegen.spec import PlantSpec

VELOCITY_SOURCES = ("observer", "gyro")

#: default clamp of the ESO innovation [rad] (codegen.observer.limited_innovation): about ten
#: counts of the lever arm's 0.3 deg encoder, above any innovation of the paper's scenarios
DEFAULT_INNOVATION_LIMIT = 0.05

STEP_INPUTS = ("state", "y", "gyro", "r", "rd", "rdd", "derived")
STEP_OUTPUTS = ("u", "kappa", "state_next", "u_unc", "estimate")


@dataclass(frozen=True)
class ControllerOptions:
    """Structural choices fixed at generation time (not tunable at run time).

    discretisation : "euler", "zoh" or "current" (see codegen.observer).
    model_assisted : keep f_nom in the law so the ESO estimates only eta - f_nom.
    velocity_source : "observer" uses xh2 in the law; "gyro" uses the measured rate.
    innovation_limit : the ESO's innovation y - xh1 is clamped to [-limit, limit] [rad];
        None: not clamped (the paper's ESO). See codegen.observer.
    """

    discretisation: str = "current"
    model_assisted: bool = False
    velocity_source: str = "observer"
    innovation_limit: float | None = DEFAULT_INNOVATION_LIMIT

    def validate(self) -> "ControllerOptions":
        if self.discretisation not in observer.DISCRETISATIONS:
            raise SpecError(
                f"discretisation {self.discretisation!r}: choose from {', '.join(observer.DISCRETISATIONS)}"
            )
        if self.velocity_source not in VELOCITY_SOURCES:
            raise SpecError(f"velocity_source {self.velocity_source!r}: choose from {VELOCITY_SOURCES}")
        limit = self.innovation_limit
        number = isinstance(limit, (int, float)) and not isinstance(limit, bool)
        if limit is not None and not (number and math.isfinite(limit) and limit > 0):
            raise SpecError(f"innovation_limit {limit!r}: a positive number of rad, or None for no limit")
        return self

    def to_json(self) -> dict:
        """The options as the manifest and the PIL check record them."""
        return {"discretisation": self.discretisation, "model_assisted": self.model_assisted,
                "velocity_source": self.velocity_source, "innovation_limit": self.innovation_limit,
                "label": self.label}

    @property
    def label(self) -> str:
        """e.g. current-plain-observer; a limit other than the default is appended (-innov0.1,
        -innovnone)."""
        parts = [self.discretisation, "model" if self.model_assisted else "plain", self.velocity_source]
        if self.innovation_limit != DEFAULT_INNOVATION_LIMIT:
            parts.append("innovnone" if self.innovation_limit is None else f"innov{self.innovation_limit:g}")
        return "-".join(parts)


class Controller:
    """CasADi Functions of the law, the ESO and the full step for one spec and option set."""

    def __init__(self, spec: PlantSpec, options: ControllerOptions | None = None) -> None:
        self.spec = spec.validate()
        self.options = (options or ControllerOptions()).validate()
        if self.options.model_assisted:  # the law evaluates f_nom every sample: refuse an unfit one
            model_check.check_nominal_drift(self.spec)
        self.b = spec.b_nominal

    # ----------------------------------------------------------------- tunables and derived
    @cached_property
    def tunable_names(self) -> list[str]:
        return [t.name for t in self.spec.tunables]

    @cached_property
    def _tunable_symbols(self) -> ca.SX:
        return ca.vertcat(*[ca.SX.sym(n) for n in self.tunable_names])

    def _tunable(self, name: str) -> ca.SX:
        return self._tunable_symbols[self.tunable_names.index(name)]

    @cached_property
    def _derived_expressions(self) -> dict[str, ca.SX]:
        h = self._tunable("prediction_time")
        limit = self._tunable("torque_limit")
        lo, hi = self.spec.input_bounds
        derived = {
            # eq. 12 as u_unc = -(k_e e + k_v (x2 - r') + eta / b - k_a r'')
            "law_k_e": 2.0 / (self.b * h**2),
            "law_k_v": 2.0 / (self.b * h),
            "law_k_a": ca.SX(1.0 / self.b),
            "law_kappa_w": control_law.weight_reduction_factor(self._tunable("control_weight"), h, self.b),
            "u_lo": ca.fmax(lo, -limit),
            "u_hi": ca.fmin(hi, limit),
        }
        derived.update(
            observer.constants(
                self.options.discretisation, self._tunable("observer_eps"), self._tunable("sample_time"),
                self.b,
            )
        )
        return derived

    @cached_property
    def derived_names(self) -> list[str]:
        return list(self._derived_expressions)

    @cached_property
    def derived(self) -> ca.Function:
        """derived(tunables) -> the constants `step` uses, in `derived_names` order."""
        return ca.Function(
            "kappa_derived",
            [self._tunable_symbols],
            [ca.vertcat(*self._derived_expressions.values())],
            ["tunables"],
            ["derived"],
        )

    def tunable_vector(self, values: dict[str, float] | None = None) -> np.ndarray:
        full = self.spec.tunable_values(values)
        return np.array([full[n] for n in self.tunable_names])

    def derived_values(self, values: dict[str, float] | None = None) -> np.ndarray:
        return np.array(self.derived(self.tunable_vector(values))).ravel()

    # ----------------------------------------------------------------- the law alone
    @cached_property
    def law_unconstrained(self) -> ca.Function:
        """u_unc(x1, x2, eta, r, rd, rdd, h): eq. 12."""
        x1, x2, eta, r, rd, rdd, h = (ca.SX.sym(n) for n in ("x1", "x2", "eta", "r", "rd", "rdd", "h"))
        u = control_law.unconstrained_torque(x1 - r, x2 - rd, eta, rdd, h, self.b)
        return ca.Function("law_unconstrained", [x1, x2, eta, r, rd, rdd, h], [u],
                           ["x1", "x2", "eta", "r", "rd", "rdd", "h"], ["u_unc"])

    @cached_property
    def law_weighted(self) -> ca.Function:
        """u_w(x1, x2, eta, r, rd, rdd, h, w): eq. 10 with kappa of eq. 11."""
        x1, x2, eta, r, rd, rdd, h, w = (
            ca.SX.sym(n) for n in ("x1", "x2", "eta", "r", "rd", "rdd", "h", "w"))
        u = control_law.weighted_torque(x1 - r, x2 - rd, eta, rdd, h, self.b, w)
        return ca.Function("law_weighted", [x1, x2, eta, r, rd, rdd, h, w], [u],
                           ["x1", "x2", "eta", "r", "rd", "rdd", "h", "w"], ["u"])

    @cached_property
    def law_constrained(self) -> ca.Function:
        """(u_cons, kappa)(x1, x2, eta, r, rd, rdd, h, u_min, u_max): eq. 21 and 22."""
        names = ("x1", "x2", "eta", "r", "rd", "rdd", "h", "u_min", "u_max")
        x1, x2, eta, r, rd, rdd, h, lo, hi = (ca.SX.sym(n) for n in names)
        u_unc = control_law.unconstrained_torque(x1 - r, x2 - rd, eta, rdd, h, self.b)
        u = control_law.constrained_torque(u_unc, lo, hi)
        kappa = control_law.reduction_factor(u, u_unc)
        return ca.Function("law_constrained", [x1, x2, eta, r, rd, rdd, h, lo, hi], [u, kappa],
                           list(names), ["u", "kappa"])

    @cached_property
    def eso_continuous(self) -> ca.Function:
        """xh' = eso(xh, y, u, eps): eq. 41 with + b u (and + f_nom(y, xh2) if model-assisted)."""
        xh, y, u, eps = ca.SX.sym("xh", 3), ca.SX.sym("y"), ca.SX.sym("u"), ca.SX.sym("eps")
        v = self.b * u
        if self.options.model_assisted:
            v = v + self.spec.nominal_drift(y, xh[1])
        return ca.Function("eso_continuous", [xh, y, u, eps],
                           [observer.continuous_derivative(xh, y, v, eps)],
                           ["xh", "y", "u", "eps"], ["xh_dot"])

    # ----------------------------------------------------------------- the full step
    @cached_property
    def _step_graph(self) -> tuple[list[ca.SX], dict[str, ca.SX], sx_ops.Names]:
        """(inputs, outputs by name, named quantities) of one step, as SX: built once, so `step`
        and `named_step` are Functions of the very same graph."""
        names = sx_ops.Names()
        state = ca.SX.sym("state", 3)
        y, gyro, r, rd, rdd = (ca.SX.sym(n) for n in ("y", "gyro", "r", "rd", "rdd"))
        derived = ca.SX.sym("derived", len(self.derived_names))
        c = {name: derived[i] for i, name in enumerate(self.derived_names)}
        form = self.options.discretisation

        limit = self.options.innovation_limit
        xh = observer.estimate(form, state, y, c, limit, names)
        velocity = gyro if self.options.velocity_source == "gyro" else xh[1]
        # f_nom / b: casadi folds the division into f_nom's constant factor (no product in the step)
        drift_torque = (names("drift_torque", self.spec.nominal_drift(y, velocity) / self.b)
                        if self.options.model_assisted else 0.0)
        eta_torque = names("eta_over_b", xh[2] + drift_torque, first=True)  # eta / b [N m]
        # eq. 12 as u_unc = -(k_e e + k_v (x2 - r') + eta / b - k_a r'')
        feedback = names("feedback", names("error_term", c["law_k_e"] * names("tracking_error", y - r))
                         + names("velocity_term", c["law_k_v"] * names("velocity_error", velocity - rd)))
        minus_u_unc = names("minus_u_unc", names("feedback_with_eta", feedback + eta_torque)
                            - names("feedforward_term", c["law_k_a"] * rdd))
        u_unc = names("u_unc", -minus_u_unc)
        u = control_law.constrained_torque(names("u_weighted", c["law_kappa_w"] * u_unc), c["u_lo"], c["u_hi"])
        names("u_constrained", u)
        if u.is_op(ca.OP_FMIN):   # the clamp's first stage, max(u_weighted, u_lo)
            names("u_above_lo", u.dep(0))
        kappa = control_law.reduction_factor(u, u_unc, c["law_kappa_w"])
        state_next = observer.update(form, state, xh, y, names("eso_torque", u + drift_torque), c, limit, names)
        outputs = {"u": u, "kappa": kappa, "state_next": state_next, "u_unc": u_unc, "estimate": xh}
        return [state, y, gyro, r, rd, rdd, derived], outputs, names

    @cached_property
    def step(self) -> ca.Function:
        """(u, kappa, state_next, u_unc, estimate) = step(state, y, gyro, r, rd, rdd, derived)."""
        inputs, outputs, _ = self._step_graph
        return ca.Function("kappa_step", inputs, [outputs[n] for n in STEP_OUTPUTS], list(STEP_INPUTS),
                           list(STEP_OUTPUTS))

    def named_step(self, outputs: tuple[str, ...] = STEP_OUTPUTS, name: str = "kappa_step") -> ca.Function:
        """The step with only `outputs` (in that order), its named quantities (innovation,
        eta_over_b, u_unc, ...) marked for the C back ends (codegen.sx_ops.named_function): the
        same computation and evaluation order as `step`, and the names reach the generated C."""
        inputs, graph, names = self._step_graph
        return sx_ops.named_function(name, inputs, [graph[n] for n in outputs], list(STEP_INPUTS), list(outputs),
                                     names)

    @cached_property
    def reduction_factor_function(self) -> ca.Function:
        """kappa_reduction_factor(u, u_unc, derived): eq. 22, kappa_w where u_unc is 0. Kept out of
        `step` in the generated C (it is only reported), so outside the step's cycle budget."""
        u, u_unc = ca.SX.sym("u"), ca.SX.sym("u_unc")
        derived = ca.SX.sym("derived", len(self.derived_names))
        kappa_w = derived[self.derived_names.index("law_kappa_w")]
        names = sx_ops.Names()   # its quantities' names reach the C, as the step's do
        kappa = control_law.reduction_factor(u, u_unc, kappa_w, names)
        return sx_ops.named_function("kappa_reduction_factor", [u, u_unc, derived], [kappa],
                                     ["u", "u_unc", "derived"], ["kappa"], names)

    def initial_state(self, y0: float = 0.0) -> np.ndarray:
        """ESO prior at start-up: at the first measurement, at rest, no perturbation."""
        return np.array([y0, 0.0, 0.0])
