"""The paper's closed-form law with a model in place of the ESO: eta = f_nom(y, v), no observer.

With exact sensors and the exact model this is the simulation setting of the paper's figs 3-6
(the law knows f, d = 0); with 20 % arm-length error and a disturbance it is the "without ESO"
controller of fig 12, whose eta is wrong by the model error plus d.

The torque comes from the spec's own law Functions (`codegen.controller.Controller`), so this
baseline cannot drift from the generated controller:

- ``"unconstrained"``: u = u_unc of eq. 12, NOT clamped (fig 3 shows torques beyond the limit);
  kappa = 1.
- ``"weighted"``: u = kappa_w u_unc of eq. 10, NOT clamped either (w only softens the demand);
  kappa = kappa_w of eq. 11 with w = tunable "control_weight".
- ``"constrained"``: u = clamp(u_unc) of eq. 21 to [max(U_min, -limit), min(U_max, limit)];
  kappa = u / u_unc of eq. 22.

The velocity v in the law and in f_nom comes from `sim.baselines.velocity` (gyro, or filtered
encoder difference).
"""

from __future__ import annotations

import casadi as ca

from kappa.codegen import control_law
from kappa.codegen.controller import Controller
from kappa.codegen.spec import PlantSpec
from kappa.sim.baselines.velocity import DEFAULT_VELOCITY_CUTOFF_HZ, VelocitySource
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample

MODES = ("constrained", "unconstrained", "weighted")


def torque_window(spec: PlantSpec, torque_limit: float) -> tuple[float, float]:
    """[u_lo, u_hi] in N m: the symmetric limit intersected with the spec's input bounds (eq. 3)."""
    lo, hi = spec.input_bounds
    return max(lo, -torque_limit), min(hi, torque_limit)


class ModelBasedLaw:
    """Eq. 10/12/21 with eta from the nominal model f_nom(y, v) instead of an observer."""

    def __init__(
        self,
        spec: PlantSpec,
        tunables: dict[str, float] | None = None,
        mode: str = "constrained",
        velocity: str = "gyro",
        velocity_cutoff_hz: float = DEFAULT_VELOCITY_CUTOFF_HZ,
        label: str | None = None,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: choose from {', '.join(MODES)}")
        self.spec = spec.validate()
        self.mode = mode
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        self.prediction_time = self.tunables["prediction_time"]
        self.control_weight = self.tunables["control_weight"]
        self.u_lo, self.u_hi = torque_window(spec, self.tunables["torque_limit"])
        self.label = label or f"model-law-{mode}-{velocity}"
        self.reports_kappa = mode != "unconstrained"  # kappa is eq. 22 or eq. 11, else 1
        self.velocity = VelocitySource(velocity, self.sample_time, velocity_cutoff_hz)
        controller = Controller(spec)
        self.b = controller.b
        self._law_unconstrained = controller.law_unconstrained
        self._law_weighted = controller.law_weighted
        self._law_constrained = controller.law_constrained
        x1, x2 = ca.SX.sym("x1"), ca.SX.sym("x2")
        self._nominal_drift = ca.Function("f_nom", [x1, x2], [spec.nominal_drift(x1, x2)])
        self.kappa_weight = float(
            control_law.weight_reduction_factor(self.control_weight, self.prediction_time, self.b)
        )

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self.velocity.reset(measurement)

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        y = measurement.position
        v = self.velocity.update(measurement)
        eta = float(self._nominal_drift(y, v))
        args = (y, v, eta, reference.r, reference.rd, reference.rdd, self.prediction_time)
        u_unc = float(self._law_unconstrained(*args))
        if self.mode == "unconstrained":
            u, demand, kappa = u_unc, u_unc, 1.0
        elif self.mode == "weighted":
            u = float(self._law_weighted(*args, self.control_weight))
            demand, kappa = u, self.kappa_weight
        else:
            u_dm, kappa_dm = self._law_constrained(*args, self.u_lo, self.u_hi)
            u, demand, kappa = float(u_dm), u_unc, float(kappa_dm)
        return ControlOutput(
            torque=u,
            kappa=kappa,
            extras={"u_demand": demand, "u_unc": u_unc, "eta": eta, "velocity": v},
        )
