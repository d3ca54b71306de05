"""Sensor models: what the controller sees of the true state at each control sample.

- `Encoder`: the HN3806 quadrature encoder, ~0.3 deg per count. The angle is rounded to the
  nearest count (|error| <= resolution / 2): the zero of a real encoder is set at a count, and
  rounding keeps the model unbiased, which floor would not.
- `Gyro`: the MPU6050 rate at its own rate (50 Hz in the paper), held between its samples,
  with optional Gaussian noise from a seeded numpy Generator and a constant bias.
- `SensorSuite`: both, plus a measurement delay in whole control samples.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from kappa.sim.interfaces import Measurement


def whole_samples(delay_s: float, sample_time: float) -> int:
    """A delay [s] as a whole number of control samples (rounded to nearest; must be >= 0)."""
    if delay_s < 0.0:
        raise ValueError(f"delay must be >= 0 s, got {delay_s}")
    return int(round(delay_s / sample_time))


class Encoder:
    """Angle quantised to multiples of `resolution_rad` (round to nearest); 0 = exact."""

    def __init__(self, resolution_rad: float = math.radians(0.3)) -> None:
        if resolution_rad < 0.0:
            raise ValueError(f"encoder resolution must be >= 0 rad, got {resolution_rad}")
        self.resolution_rad = float(resolution_rad)

    def read(self, angle_rad: float) -> float:
        q = self.resolution_rad
        return angle_rad if q == 0.0 else q * round(angle_rad / q)

    def describe(self) -> str:
        if self.resolution_rad == 0.0:
            return "exact encoder"
        return f"encoder {self.resolution_rad:.4g}/count"


class Gyro:
    """Rate gyro sampled at `rate_hz` and held in between; rate_hz None = fresh every control sample.

    A gyro sample falls due at k / rate_hz; it is taken at the first control instant at or after
    that time (the simulator knows the state only at control instants), so with a rate that
    divides the control rate (50 Hz vs 500 Hz) the gyro instants are exact.
    """

    def __init__(self, rate_hz: float | None = 50.0, noise_std_rad_s: float = 0.0, seed: int = 0,
                 bias_rad_s: float = 0.0) -> None:
        if rate_hz is not None and rate_hz <= 0.0:
            raise ValueError(f"gyro rate must be > 0 Hz, got {rate_hz}")
        self.rate_hz = rate_hz
        self.noise_std_rad_s = float(noise_std_rad_s)
        self.bias_rad_s = float(bias_rad_s)
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the noise stream and the hold: a rerun gives the same readings."""
        self._rng = np.random.default_rng(self.seed)
        self._next_due = 0.0
        self._held = 0.0

    def read(self, t: float, rate_rad_s: float) -> float:
        if self.rate_hz is None or t >= self._next_due - 1e-9:
            noise = self._rng.normal(0.0, self.noise_std_rad_s) if self.noise_std_rad_s > 0.0 else 0.0
            self._held = rate_rad_s + noise
            if self.bias_rad_s:
                self._held += self.bias_rad_s
            if self.rate_hz is not None:
                period = 1.0 / self.rate_hz
                # next tick strictly after t (ticks at whole multiples of the period)
                self._next_due = (math.floor(t / period + 1e-9) + 1) * period
        return self._held

    def describe(self) -> str:
        rate = "every sample" if self.rate_hz is None else f"{self.rate_hz:g} Hz"
        noise = f", noise {self.noise_std_rad_s:g}" if self.noise_std_rad_s else ""
        bias = f", bias {self.bias_rad_s:g}" if self.bias_rad_s else ""
        return f"gyro {rate}{noise}{bias}"


class SensorSuite:
    """Encoder, optional gyro and a measurement delay (whole control samples, rounded).

    With a delay of n samples the controller at sample k gets the readings taken at sample k - n
    (the first reading repeats until then); `Measurement.t` is the time the controller receives it.
    """

    def __init__(self, encoder: Encoder | None = None, gyro: Gyro | None = None,
                 measurement_delay_s: float = 0.0) -> None:
        self.encoder = encoder if encoder is not None else Encoder()
        self.gyro = gyro
        self.measurement_delay_s = float(measurement_delay_s)
        self.reset(1.0)

    @classmethod
    def exact(cls) -> "SensorSuite":
        """No quantisation, noise-free gyro every sample, no delay: the exact-model scenarios."""
        return cls(Encoder(0.0), Gyro(rate_hz=None), 0.0)

    def reset(self, sample_time: float) -> None:
        """Prepare for a run at `sample_time` [s]: clear the delay line and the gyro hold."""
        self.delay_samples = whole_samples(self.measurement_delay_s, sample_time)
        self._line: deque[tuple[float, float | None]] = deque(maxlen=self.delay_samples + 1)
        if self.gyro is not None:
            self.gyro.reset()

    def read(self, t: float, angle_rad: float, rate_rad_s: float) -> Measurement:
        """The measurement the controller gets at t [s] from the true (angle, rate)."""
        reading = (
            self.encoder.read(angle_rad),
            self.gyro.read(t, rate_rad_s) if self.gyro is not None else None,
        )
        line = self._line
        if not line:  # start-up: the line is full of the first reading
            line.extend([reading] * line.maxlen)
        else:
            line.append(reading)
        position, gyro = line[0]
        return Measurement(t, position, gyro)

    def describe(self) -> str:
        parts = [self.encoder.describe(), self.gyro.describe() if self.gyro else "no gyro"]
        if self.measurement_delay_s:
            parts.append(f"delay {self.measurement_delay_s * 1e3:g} ms")
        return ", ".join(parts)
