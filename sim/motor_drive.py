"""The board's motor stage around a controller: achievable torque, duty, saturation (firmware/src/control.c).

Every control period the firmware (and this wrapper, for sim and SIL) takes the ESO's rate
estimate of the previous period, omega_hat, and

1. computes the torque range the motor can deliver there (`DCMotor.torque_range`),
2. runs the law with the tighter of that and the declared bounds (eq. 21 with time-varying
   bounds, `sim.motor.tightened_bounds`), so the ESO predicts with the torque actually asked for
   and kappa = u / u_unc (eq. 22) reports the true reduction,
3. turns the torque into PWM counts at the same omega_hat (`sim.motor.duty_counts`), and
4. reports the torque the motor delivers at that duty and omega_hat (`torque_delivered`) and
   whether the motor limited the torque (`duty_saturated`: its bound was the active one, or the
   duty was clipped).

One omega_hat for the range and the duty: the torque at a motor bound maps to a duty inside the
limit, so the delivered torque is the law's. A controller that cannot take bounds (the baselines)
gets its duty clipped instead, and its rate is the gyro's (0 without one).
"""

from __future__ import annotations

import math

from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample
from kappa.sim.motor import PWM_PERIOD_COUNTS, DCMotor, duty_counts_clipped, tightened_bounds


class MotorDrive:
    """A SampledController whose torque goes through the board's motor stage (module docstring).

    `controller` may offer `declared_torque_bounds()` and `set_torque_bounds(lo, hi)` (the kappa
    law in Python and the float SIL do); extras gain "duty", "duty_saturated" (0/1),
    "torque_delivered" [N m], "torque_bound_lo" and "torque_bound_hi" [N m].
    """

    def __init__(self, controller, motor: DCMotor) -> None:
        self.controller = controller
        self.motor = motor
        self.label = controller.label
        self.sample_time = controller.sample_time
        self.reports_kappa = getattr(controller, "reports_kappa", None)
        self._bounded = getattr(controller, "takes_torque_bounds", hasattr(controller, "set_torque_bounds"))
        self.declared = (controller.declared_torque_bounds() if hasattr(controller, "declared_torque_bounds")
                         else (-math.inf, math.inf))
        self.rate = 0.0

    def __getattr__(self, name: str):   # tunables, spec, ... of the wrapped controller
        if name == "controller":
            raise AttributeError(name)
        return getattr(self.controller, name)

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self.controller.reset(measurement, reference)
        self.rate = 0.0

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        achievable = self.motor.torque_range(self.rate)
        lo, hi = tightened_bounds(self.declared, achievable)
        if self._bounded:
            self.controller.set_torque_bounds(lo, hi)
        out = self.controller.step(measurement, reference)
        if not self._bounded and not lo <= out.torque <= hi:
            out.torque = min(max(out.torque, lo), hi)   # the fixed-point build's clamp after the step
            u_unc = out.extras.get("u_unc")
            if u_unc is not None and abs(u_unc) > 1e-9:
                out.kappa = out.torque / u_unc         # eq. 22 of the torque sent, as telemetry does
        counts, clipped = duty_counts_clipped(self.motor, out.torque, self.rate)
        # at a bound to float32 rounding (the C controllers hold the bounds in float32)
        near = 1e-6 * max(1.0, abs(lo), abs(hi))
        limited = (out.torque <= lo + near and lo > self.declared[0] + near) or \
            (out.torque >= hi - near and hi < self.declared[1] - near)
        duty = counts / PWM_PERIOD_COUNTS
        out.extras.update({
            "duty": duty,
            "duty_saturated": float(limited or clipped),
            "torque_delivered": self.motor.delivered(counts, self.rate),
            "torque_bound_lo": lo,
            "torque_bound_hi": hi,
        })
        rate = out.extras.get("xh2")
        if rate is None:
            rate = measurement.gyro if measurement.gyro is not None else 0.0
        self.rate = float(rate) if math.isfinite(rate) else 0.0
        return out
