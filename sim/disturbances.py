"""External disturbances d(t) [position unit/s^2, rad/s^2 for the lever arm], added to x2' (eq. 1).

Each is an SX expression of t, so the plant integrator evaluates d exactly at its RK4 stage
times instead of holding it over the sample; `key` identifies a disturbance for caching the
compiled integrator.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class Disturbance:
    """d(t) [rad/s^2] given by `expression`; `evaluate` is its vectorised numeric twin.

    `symbol_type` is the CasADi symbol class `expression` accepts (SX unless it needs MX).
    """

    symbol_type = ca.SX

    def expression(self, t: ca.SX) -> ca.SX:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    @property
    def key(self) -> tuple:
        """Hashable identity: two disturbances with equal keys give the same d(t)."""
        raise NotImplementedError

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.size == 0:
            return t.copy()
        symbol = ca.SX.sym("t")
        fn = ca.Function("d", [symbol], [ca.densify(ca.SX(self.expression(symbol)))])
        return np.asarray(fn.map(t.size, "serial")(np.atleast_1d(t).reshape(1, -1))).reshape(t.shape)

    def __repr__(self) -> str:
        return f"<{type(self).__name__}: {self.describe()}>"


class NoDisturbance(Disturbance):
    """d = 0."""

    def expression(self, t: ca.SX) -> ca.SX:
        return ca.SX(0.0)

    def describe(self) -> str:
        return "no disturbance"

    @property
    def key(self) -> tuple:
        return ("none",)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return np.zeros(np.shape(t))


class Sinusoid(Disturbance):
    """d = amplitude sin(omega t): the paper's 0.3 sin(0.5 t) of figs. 10-13 by default."""

    def __init__(self, amplitude: float = 0.3, omega_rad_s: float = 0.5) -> None:
        self.amplitude = float(amplitude)
        self.omega_rad_s = float(omega_rad_s)

    def expression(self, t: ca.SX) -> ca.SX:
        return self.amplitude * ca.sin(self.omega_rad_s * t)

    def describe(self) -> str:
        return f"d = {self.amplitude:g} sin({self.omega_rad_s:g} t) rad/s^2"

    @property
    def key(self) -> tuple:
        return ("sinusoid", self.amplitude, self.omega_rad_s)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return self.amplitude * np.sin(self.omega_rad_s * np.asarray(t, dtype=float))


class Constant(Disturbance):
    """d = value [position unit/s^2] for all t (a constant load)."""

    def __init__(self, value: float) -> None:
        self.value = float(value)

    def expression(self, t: ca.SX) -> ca.SX:
        return ca.SX(self.value)

    def describe(self) -> str:
        return f"d = {self.value:g} (constant)"

    @property
    def key(self) -> tuple:
        return ("constant", self.value)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return np.full(np.shape(t), self.value)


class StepDisturbance(Disturbance):
    """d = amplitude for t >= t0, else 0 (a load applied at t0)."""

    def __init__(self, amplitude: float, t0: float = 0.0) -> None:
        self.amplitude = float(amplitude)
        self.t0 = float(t0)

    def expression(self, t: ca.SX) -> ca.SX:
        return ca.if_else(t >= self.t0, self.amplitude, 0.0)

    def describe(self) -> str:
        return f"d = {self.amplitude:g} from t = {self.t0:g} s"

    @property
    def key(self) -> tuple:
        return ("step", self.amplitude, self.t0)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.where(t >= self.t0, self.amplitude, 0.0)


class BandLimitedNoise(Disturbance):
    """Band-limited noise: a random-phase multisine, flat in power from ~0 to bandwidth_hz.

    d(t) = sum_k a sin(2 pi f_k t + phi_k), f_k = k bandwidth_hz / n (k = 1..n), phases phi_k
    uniform on [0, 2 pi) from numpy's default_rng(seed), a = std sqrt(2 / n) so that the RMS of d
    over a period n / bandwidth_hz is exactly `std`. Its values are close to Gaussian for n >= 20
    and, unlike filtered white noise, d is a smooth function of t: the plant's RK4 evaluates it
    exactly at its stage times, and the same seed gives the same d on every machine.
    """

    def __init__(self, std: float, bandwidth_hz: float, seed: int = 0, components: int = 64) -> None:
        if not (std >= 0.0 and bandwidth_hz > 0.0 and components >= 1):
            raise ValueError("band-limited noise needs std >= 0, bandwidth_hz > 0 and components >= 1")
        self.std, self.bandwidth_hz, self.seed, self.components = float(std), float(bandwidth_hz), int(seed), int(components)
        rng = np.random.default_rng(self.seed)
        self.phases = rng.uniform(0.0, 2.0 * np.pi, self.components)
        self.frequencies_hz = np.arange(1, self.components + 1) * self.bandwidth_hz / self.components
        self.amplitude = self.std * np.sqrt(2.0 / self.components)

    def expression(self, t: ca.SX) -> ca.SX:
        w = 2.0 * np.pi * self.frequencies_hz
        return sum(self.amplitude * ca.sin(float(wk) * t + float(pk)) for wk, pk in zip(w, self.phases))

    def describe(self) -> str:
        return (f"band-limited noise, RMS {self.std:g}, 0-{self.bandwidth_hz:g} Hz ({self.components} sines,"
                f" seed {self.seed})")

    @property
    def key(self) -> tuple:
        return ("noise", self.std, self.bandwidth_hz, self.seed, self.components)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        w = 2.0 * np.pi * self.frequencies_hz
        return (self.amplitude * np.sin(np.multiply.outer(t, w) + self.phases)).sum(axis=-1)


class SampledDisturbance(Disturbance):
    """d(t) from samples (t_i, d_i), e.g. a CSV file: linear between samples, held outside them.

    The integrator evaluates it at its stage times through a CasADi linear interpolant, so its
    period Function is built in MX (`symbol_type`), not SX.
    """

    symbol_type = ca.MX

    def __init__(self, t, d, origin: str = "samples") -> None:
        t = np.asarray(t, dtype=float)
        d = np.asarray(d, dtype=float)
        if t.ndim != 1 or t.shape != d.shape or len(t) < 2:
            raise ValueError("a sampled disturbance needs at least 2 samples (t, d)")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(d))) or np.any(np.diff(t) <= 0.0):
            raise ValueError("a sampled disturbance needs finite samples at strictly increasing times")
        self.t_samples, self.d_samples, self.origin = t, d, origin
        # hold the end values: extend the table so the interpolant never extrapolates a slope
        grid = np.concatenate([[t[0] - 1e6], t, [t[-1] + 1e6]])
        values = np.concatenate([[d[0]], d, [d[-1]]])
        self._table = ca.interpolant("d_table", "linear", [grid.tolist()], values.tolist())

    def expression(self, t):
        return self._table(t)

    def describe(self) -> str:
        return f"d from {self.origin} ({len(self.t_samples)} samples, linear)"

    @property
    def key(self) -> tuple:
        return ("samples", self.origin, self.t_samples.tobytes(), self.d_samples.tobytes())

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(t, dtype=float), self.t_samples, self.d_samples)
