"""Where a baseline gets its angular rate from: the gyro, or a filtered encoder difference.

Both baselines that need x2 (the model-based law and adaptive backstepping) take it the same way,
so a comparison gives them the same sensors as the ESO controller they are compared with:

- ``"gyro"``: the measured rate, used as is (the measurement must carry one).
- ``"difference"``: the backward difference (y[k] - y[k-1]) / Ts of the encoder angle, filtered
  by a first-order low-pass with cutoff fc, discretised exactly for a held input:

      v[k] = v[k-1] + a (dy[k] / Ts - v[k-1]),    a = 1 - exp(-2 pi fc Ts)

  One encoder count q [rad] in one sample is a raw rate step of q / Ts (about 0.52 rad/s for the
  paper's 0.3 deg encoder at Ts = 10 ms, 2.6 rad/s at 2 ms); the filter scales its peak by a.
  The default fc = 10 Hz keeps the phase lag at the closed-loop natural frequency sqrt(2)/h
  (7 rad/s for h = 0.2 s) near 6 deg while cutting the quantisation spikes by 3-9x.
"""

from __future__ import annotations

import math

from kappa.sim.interfaces import Measurement

VELOCITY_SOURCES = ("gyro", "difference")

#: Default cutoff [Hz] of the low-pass on the encoder difference.
DEFAULT_VELOCITY_CUTOFF_HZ = 10.0


class VelocitySource:
    """Angular rate [rad/s] per sample from a `Measurement`, by the chosen `source`."""

    def __init__(self, source: str, sample_time: float, cutoff_hz: float = DEFAULT_VELOCITY_CUTOFF_HZ) -> None:
        if source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity {source!r}: choose from {', '.join(VELOCITY_SOURCES)}")
        if not sample_time > 0.0:
            raise ValueError(f"sample_time {sample_time} s must be positive")
        if not cutoff_hz > 0.0:
            raise ValueError(f"velocity cutoff {cutoff_hz} Hz must be positive")
        self.source = source
        self.sample_time = float(sample_time)
        self.cutoff_hz = float(cutoff_hz)
        self.smoothing = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * sample_time)
        self._last_position = 0.0
        self._rate = 0.0

    def reset(self, measurement: Measurement) -> None:
        """Start at rest at the first measured angle."""
        self._last_position = measurement.position
        self._rate = 0.0

    def update(self, measurement: Measurement) -> float:
        """The rate [rad/s] to use at this sample."""
        if self.source == "gyro":
            if measurement.gyro is None:
                raise ValueError("velocity='gyro' but the measurement carries no gyro reading")
            return float(measurement.gyro)
        raw = (measurement.position - self._last_position) / self.sample_time
        self._last_position = measurement.position
        self._rate += self.smoothing * (raw - self._rate)
        return self._rate
