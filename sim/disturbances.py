"""External disturbances d(t) [rad/s^2], added to x2' as in eq. 1.

Each is an SX expression of t, so the plant integrator evaluates d exactly at its RK4 stage
times instead of holding it over the sample; `key` identifies a disturbance for caching the
compiled integrator.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class Disturbance:
    """d(t) [rad/s^2] given by `expression`; `evaluate` is its vectorised numeric twin."""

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
