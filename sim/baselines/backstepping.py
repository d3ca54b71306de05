r"""Adaptive backstepping with tuning functions (paper appendix 2; Krstic, Kanellakopoulos and
Kokotovic, "Nonlinear and Adaptive Control Design", 1995, ch. 4).

Plant, in the parametric form the design needs:

    x1' = x2
    x2' = theta phi(x) + b u + d,      theta, b unknown constants, sign(b) known

with the regressor phi(x) = f_nom(x1, x2), the spec's drift at nominal physical values, and one
unknown scale theta (true value 1 on the nominal plant). For the lever arm f = -G cos(x1) / I_o
is exactly a multiple of cos(x1), so the 20 % arm-length error is exactly theta = 1.2 / 1.44 and
b = b_nom / 1.44; for other plants one scale is an approximation the adaptation absorbs as best
it can. b enters through p = 1/b (estimate p_hat), so that u = p_hat u_bar.

Design (reference xr with xr', xr''):

    z1 = x1 - xr,                  alpha1 = -c1 z1
    z2 = x2 - alpha1 - xr'  = x2 + c1 z1 - xr'
    z1' = z2 - c1 z1
    z2' = theta phi + b u + d + c1 (x2 - xr') - xr''     (alpha1' = -c1 (x2 - xr'): no theta in it,
                                                          so tau1 = 0 and tau2 = phi z2)
    u_bar = alpha2 = -c2 z2 - z1 - theta_hat phi - c1 (x2 - xr') + xr''
    u     = p_hat u_bar

With b p_hat = 1 - b p_tilde (p_tilde = p - p_hat, theta_tilde = theta - theta_hat):

    z2' = -z1 - c2 z2 + theta_tilde phi - b p_tilde u_bar + d

and the Lyapunov function V = z1^2/2 + z2^2/2 + theta_tilde^2/(2 Gamma) + |b| p_tilde^2/(2 gamma)
has

    V' = -c1 z1^2 - c2 z2^2 + z2 d + theta_tilde (tau2 - theta_hat'/Gamma)
         - p_tilde (b u_bar z2 + |b| p_hat'/gamma),

so the update laws

    theta_hat' = Gamma tau2 = Gamma phi z2,      p_hat' = -gamma sign(b) u_bar z2

leave V' = -c1 z1^2 - c2 z2^2 + z2 d: z -> 0 without d, bounded with a bounded d.

Discretisation and safeguards (all documented choices, not part of the textbook design):

- The law is evaluated at each sample with the current estimates; the update laws are integrated
  by forward Euler over Ts afterwards (theta_hat += Ts Gamma phi z2, ...).
- Projection: theta_hat is clamped to `theta_bounds` (default [-2, 4]) and p_hat to
  p_nom * `p_ratio_bounds` (default [0.25, 4]: b within a factor 4 of nominal, which also keeps
  sign(p_hat) = sign(b) and u = p_hat u_bar well defined).
  For a box that contains the true value, clamping after the Euler step is the projection
  of the update and does not increase V.
- Actuator saturation: the torque is clamped to the limit. The p-update then uses the applied
  virtual input u_eff = u_applied / p_hat instead of u_bar: b u_applied = u_eff - b p_tilde u_eff
  holds exactly, so the p_tilde terms still cancel and the mismatch appears only as the
  bounded term z2 (u_eff - u_bar) instead of winding p_hat up while saturated.

Gains: c1 = c2 = c with the nominal z-dynamics matched in natural frequency to the kappa law.
The z-system z' = [[-c1, 1], [-1, -c2]] z has characteristic polynomial
s^2 + (c1 + c2) s + (c1 c2 + 1); the law's error dynamics (eq. 14) are s^2 + (2/h) s + 2/h^2,
natural frequency sqrt(2)/h. Equal natural frequency: c1 c2 + 1 = 2/h^2, and with c1 = c2
(the symmetric choice) c = sqrt(2/h^2 - 1), e.g. c = 7 /s for h = 0.2 s: poles -7 +- 1j, damping
sqrt(1 - h^2/2) = 0.99 instead of 0.71. Both coefficients cannot be matched with this V: the
cross terms +-1 force c1 c2 + 1 <= (c1 + c2)^2/4 + 1, i.e. damping >= sqrt(1 - h^2/2).

Adaptation gains: Gamma = 2 [s^2/rad^2], gamma = 1e-3 [N m s^4/rad^3] by default, picked on the
lever arm with 20 % arm-length error, d = 0.3 sin(0.5 t), the default periodic path, 0.3 deg
encoder and 50 Hz gyro, at Ts = 2 and 10 ms with either velocity source: without adaptation the
RMS error (last 20 of 40 s) is about 0.032 rad, with these gains 0.002-0.004 rad at a peak torque
near 0.6 N m (unsaturated). Gamma = 5-10 or gamma = 3e-3 saturate the torque in the first
seconds and, with the differenced velocity, drive theta_hat to its clamps.

Velocity x2: from `sim.baselines.velocity` (gyro, or the filtered encoder difference), so the
comparison of fig. 13 can give backstepping exactly the ESO controller's sensors.
"""

from __future__ import annotations

import math

import casadi as ca

from kappa.codegen.spec import PlantSpec
from kappa.sim.baselines.model_law import torque_window
from kappa.sim.baselines.velocity import DEFAULT_VELOCITY_CUTOFF_HZ, VelocitySource
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample


def matched_gain(prediction_time: float) -> float:
    """c [1/s] with c1 = c2 = c giving the z-dynamics the law's natural frequency sqrt(2)/h."""
    square = 2.0 / prediction_time**2 - 1.0
    if square <= 0.0:
        raise ValueError(f"prediction_time {prediction_time} s: need h < sqrt(2) s for a real gain")
    return math.sqrt(square)


class AdaptiveBackstepping:
    """Tuning-function adaptive backstepping for x'' = theta f_nom(x) + b u + d, b via p = 1/b."""

    def __init__(
        self,
        spec: PlantSpec,
        tunables: dict[str, float] | None = None,
        c1: float | None = None,
        c2: float | None = None,
        theta_gain: float = 2.0,
        p_gain: float = 1e-3,
        theta_bounds: tuple[float, float] = (-2.0, 4.0),
        p_ratio_bounds: tuple[float, float] = (0.25, 4.0),
        velocity: str = "gyro",
        velocity_cutoff_hz: float = DEFAULT_VELOCITY_CUTOFF_HZ,
        label: str = "backstepping",
    ) -> None:
        """c1, c2 [1/s]: default `matched_gain(h)` of the tunable prediction_time h.

        theta_gain Gamma [s^2/rad^2] and p_gain gamma [N m s^4/rad^3] are the adaptation gains
        (defaults: see the module docstring). Initial estimates: see `reset`.
        """
        self.spec = spec.validate()
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        c = matched_gain(self.tunables["prediction_time"])
        self.c1 = float(c if c1 is None else c1)
        self.c2 = float(c if c2 is None else c2)
        self.theta_gain = float(theta_gain)
        self.p_gain = float(p_gain)
        self.b_sign = math.copysign(1.0, spec.b_nominal)
        self.p_nominal = 1.0 / spec.b_nominal
        self.theta_bounds = (float(theta_bounds[0]), float(theta_bounds[1]))
        lo, hi = (self.p_nominal * r for r in p_ratio_bounds)
        self.p_bounds = (min(lo, hi), max(lo, hi))
        if not (self.theta_bounds[0] <= 1.0 <= self.theta_bounds[1] and p_ratio_bounds[0] <= 1.0 <= p_ratio_bounds[1]):
            raise ValueError("theta_bounds and p_ratio_bounds must contain the nominal value 1")
        if min(p_ratio_bounds) <= 0.0:
            raise ValueError("p_ratio_bounds must be positive: p_hat keeps the sign of b")
        self.u_lo, self.u_hi = torque_window(spec, self.tunables["torque_limit"])
        self.label = label
        self.reports_kappa = False
        self.velocity = VelocitySource(velocity, self.sample_time, velocity_cutoff_hz)
        x1, x2 = ca.SX.sym("x1"), ca.SX.sym("x2")
        self._regressor = ca.Function("phi", [x1, x2], [spec.nominal_drift(x1, x2)])
        self.theta_hat = 1.0
        self.p_hat = self.p_nominal

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        """Initial estimates are the nominal model: theta_hat = 1, p_hat = 1 / b_nom."""
        self.velocity.reset(measurement)
        self.theta_hat = 1.0
        self.p_hat = self.p_nominal

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        x1 = measurement.position
        x2 = self.velocity.update(measurement)
        phi = float(self._regressor(x1, x2))
        z1 = x1 - reference.r
        z2 = x2 + self.c1 * z1 - reference.rd
        u_bar = -self.c2 * z2 - z1 - self.theta_hat * phi - self.c1 * (x2 - reference.rd) + reference.rdd
        demand = self.p_hat * u_bar
        torque = min(max(demand, self.u_lo), self.u_hi)
        u_eff = torque / self.p_hat  # = u_bar unless saturated
        ts = self.sample_time
        self.theta_hat = _clamp(self.theta_hat + ts * self.theta_gain * phi * z2, self.theta_bounds)
        self.p_hat = _clamp(self.p_hat - ts * self.p_gain * self.b_sign * u_eff * z2, self.p_bounds)
        return ControlOutput(
            torque=torque,
            kappa=1.0,
            extras={
                "u_demand": demand,
                "z1": z1,
                "z2": z2,
                "theta_hat": self.theta_hat,
                "p_hat": self.p_hat,
                "velocity": x2,
            },
        )


def _clamp(value: float, bounds: tuple[float, float]) -> float:
    return min(max(value, bounds[0]), bounds[1])
