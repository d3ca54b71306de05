"""What a sampled controller sees and returns: the seam between plant simulation and controllers.

Every controller in `sim` (the kappa law, its SIL and PIL twins, NMPC, backstepping, PID) is a
`SampledController`: once per sample time it gets a `Measurement` and a `ReferenceSample` and
returns a `ControlOutput`; the simulator holds `torque` over the sample (zero-order hold).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol


@dataclass(frozen=True)
class Measurement:
    """Sensor readings at one sample: what firmware would have. gyro is None without a gyro."""

    t: float  # [s]
    position: float  # [rad], quantised by the encoder model
    gyro: float | None = None  # [rad/s]


@dataclass(frozen=True)
class ReferenceSample:
    """Desired position and its exact first two derivatives at one instant."""

    r: float  # [rad]
    rd: float  # [rad/s]
    rdd: float  # [rad/s^2]


@dataclass
class ControlOutput:
    """Torque command [N m] and the reduction factor kappa of eq. 22 (1 where not meaningful)."""

    torque: float
    kappa: float = 1.0
    extras: dict[str, float] = field(default_factory=dict)  # e.g. ESO estimates, u_unc


def kappa_extras(u_unc: float, estimate, input_gain: float) -> dict[str, float]:
    """The extras every kappa back end reports: u_unc [N m] and the ESO estimate xh1..xh3.

    The controller keeps the third ESO state as eta / b [N m] (codegen.observer); xh3 is
    reported in acceleration units, eta = b * that state, so traces and plots compare it with
    the plant's eta directly.
    """
    return {"u_unc": float(u_unc), "xh1": float(estimate[0]), "xh2": float(estimate[1]),
            "xh3": float(estimate[2]) * input_gain}


class SampledController(Protocol):
    label: str
    sample_time: float  # [s]

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        """Prepare for a run that starts with this measurement."""

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        """One control period: read, compute, return the torque to hold until the next sample."""
