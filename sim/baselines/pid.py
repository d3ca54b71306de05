"""PID baseline in the manner of Brett Beauregard's Arduino PID library (PID_v1, P on error).

Per sample, exactly as the library's Compute() with fixed sample time Ts:

    error      = r - y
    outputSum += ki * error,              ki = Ki Ts        (integral, accumulated per sample)
    outputSum  = clamp(outputSum, u_lo, u_hi)               (the library's anti-windup)
    u          = clamp(kp * error + outputSum - kd * dInput, u_lo, u_hi),   kd = Kd / Ts

with dInput = y[k] - y[k-1]: derivative on measurement, so a reference step gives no derivative
kick (and the reference's own rate is not fed forward, as in the library).

Tuning: linearised nominal plant y'' = b u (gravity and other drift treated as a disturbance the
integral removes), i.e. P(s) = b / s^2. With C(s) = Kp + Ki/s + Kd s the closed loop has the
characteristic polynomial (derivative on measurement only moves zeros)

    s^3 + b Kd s^2 + b Kp s + b Ki.

Comparable bandwidth to the kappa law with prediction time h: keep its pair (-1 +- j)/h of eq. 14
(natural frequency sqrt(2)/h) and add the integral pole at -a, a = 1/h:

    (s + a)(s^2 + 2 s/h + 2/h^2) = s^3 + 3/h s^2 + 4/h^2 s + 2/h^3      (a = 1/h)

    Kd = 3 / (b h),   Kp = 4 / (b h^2),   Ki = 2 / (b h^3)

(for general a: Kd = (a + 2/h)/b, Kp = (2a/h + 2/h^2)/b, Ki = 2a/(b h^2)). For the lever arm
(b = 42.9 /(kg m^2), h = 0.2 s): Kp = 2.33 N m/rad, Ki = 5.83 N m/(rad s), Kd = 0.35 N m s/rad.

Derivative low-pass (needed for noise, and on by default): one encoder count q = 0.3 deg in one
sample makes the pure library derivative jump by Kd q / Ts, 0.18 N m at Ts = 10 ms and 0.9 N m
at 2 ms, i.e. up to the whole torque limit on every count. The default filters dInput / Ts with
the same first-order 10 Hz low-pass as the baselines' differenced velocity
(`sim.baselines.velocity`); derivative_cutoff_hz=None gives the library's unfiltered derivative.
"""

from __future__ import annotations

import math

import numpy as np

from kappa.codegen.spec import PlantSpec
from kappa.sim.baselines.model_law import torque_window
from kappa.sim.baselines.velocity import DEFAULT_VELOCITY_CUTOFF_HZ, VelocitySource
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample


def pid_gains(b: float, prediction_time: float, integral_pole: float | None = None) -> tuple[float, float, float]:
    """(Kp [N m/rad], Ki [N m/(rad s)], Kd [N m s/rad]) placing s^3 + b Kd s^2 + b Kp s + b Ki at
    (s + a)(s^2 + 2 s/h + 2/h^2), a = integral_pole [1/s] (default 1/h)."""
    h = prediction_time
    a = 1.0 / h if integral_pole is None else float(integral_pole)
    return (2.0 * a / h + 2.0 / h**2) / b, 2.0 * a / h**2 / b, (a + 2.0 / h) / b


def designed_polynomial(prediction_time: float, integral_pole: float | None = None) -> np.ndarray:
    """Monic coefficients [1, c2, c1, c0] of the designed closed-loop polynomial."""
    h = prediction_time
    a = 1.0 / h if integral_pole is None else float(integral_pole)
    return np.poly([-a, (-1 + 1j) / h, (-1 - 1j) / h]).real


class ArduinoPID:
    """Fixed-rate PID with derivative on measurement and clamped integral, as PID_v1."""

    def __init__(
        self,
        spec: PlantSpec,
        tunables: dict[str, float] | None = None,
        kp: float | None = None,
        ki: float | None = None,
        kd: float | None = None,
        integral_pole: float | None = None,
        derivative_cutoff_hz: float | None = DEFAULT_VELOCITY_CUTOFF_HZ,
        label: str = "pid",
    ) -> None:
        """Gains Kp, Ki, Kd in continuous units; any not given come from `pid_gains`."""
        self.spec = spec.validate()
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        designed = pid_gains(spec.b_nominal, self.tunables["prediction_time"], integral_pole)
        self.Kp, self.Ki, self.Kd = (
            float(given if given is not None else d) for given, d in zip((kp, ki, kd), designed)
        )
        # the library's per-sample gains (SetTunings with SampleTime)
        self.kp = self.Kp
        self.ki = self.Ki * self.sample_time
        self.kd = self.Kd / self.sample_time
        self.u_lo, self.u_hi = torque_window(spec, self.tunables["torque_limit"])
        self.label = label
        self.reports_kappa = False
        cutoff = math.inf if derivative_cutoff_hz is None else derivative_cutoff_hz
        self._rate = VelocitySource("difference", self.sample_time, cutoff)
        self.output_sum = 0.0

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        """The library's Initialize() with output 0: outputSum = 0, lastInput = y."""
        self._rate.reset(measurement)
        self.output_sum = 0.0

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        y = measurement.position
        error = reference.r - y
        d_input = self._rate.update(measurement) * self.sample_time  # filtered y[k] - y[k-1]
        self.output_sum = min(max(self.output_sum + self.ki * error, self.u_lo), self.u_hi)
        demand = self.kp * error + self.output_sum - self.kd * d_input
        torque = min(max(demand, self.u_lo), self.u_hi)
        return ControlOutput(
            torque=torque,
            kappa=1.0,
            extras={"u_demand": demand, "integral": self.output_sum, "error": error},
        )
