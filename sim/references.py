"""Reference trajectories r(t) with exact first and second derivatives.

Each reference is written once, as a CasADi SX expression of t; r' and r'' come from algorithmic
differentiation (`ca.jacobian`), so the law's feed-forward terms (eq. 10) never disagree with the
path through a hand-differentiated copy. The three are compiled into one `ca.Function` that is
evaluated per instant (`sample`) or over a whole time grid at once (`evaluate`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from kappa.codegen.spec import PlantSpec
from kappa.sim.interfaces import ReferenceSample


def smoothstep5(s: ca.SX) -> ca.SX:
    """Quintic blend 0 -> 1 on s in [0, 1], flat outside: zero slope and curvature at both ends."""
    s = ca.fmin(ca.fmax(s, 0.0), 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


class Reference:
    """A reference given by `expression(t)`; derivatives by AD, compiled once per instance."""

    name = "reference"

    def expression(self, t: ca.SX) -> ca.SX:
        """r(t) [rad] as an SX expression of the scalar symbol t [s]."""
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def __init__(self) -> None:
        t = ca.SX.sym("t")
        r = self.expression(t)
        rd = ca.densify(ca.jacobian(r, t))  # dense: a step's structural zeros become numbers
        rdd = ca.densify(ca.jacobian(rd, t))
        self.function = ca.Function(f"ref_{self.name}", [t], [r, rd, rdd], ["t"], ["r", "rd", "rdd"])

    def sample(self, t: float) -> ReferenceSample:
        r, rd, rdd = self.function(float(t))
        return ReferenceSample(float(r), float(rd), float(rdd))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(r [rad], r' [rad/s], r'' [rad/s^2]) on the grid t [s], one vectorised call."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.size == 0:
            return t.copy(), t.copy(), t.copy()
        r, rd, rdd = self.function.map(t.size, "serial")(t.reshape(1, -1))
        shape = t.shape
        return (np.asarray(r).reshape(shape), np.asarray(rd).reshape(shape), np.asarray(rdd).reshape(shape))

    def check_ranges(self, spec: PlantSpec, duration_s: float, sample_time: float = 1e-3) -> None:
        """Raise ValueError if r, r', r'' leave the spec's declared ranges on [0, duration_s]."""
        t = np.arange(0.0, duration_s + sample_time / 2, sample_time)
        for values, key in zip(self.evaluate(t), ("position", "velocity", "acceleration")):
            rng = spec.ranges[key]
            lo, hi = float(values.min()), float(values.max())
            if lo < rng.min or hi > rng.max:
                raise ValueError(
                    f"{self.describe()}: {key} spans [{lo:.4g}, {hi:.4g}] {rng.unit}, outside the"
                    f" spec's range [{rng.min:g}, {rng.max:g}] {rng.unit} on [0, {duration_s:g}] s"
                )

    def __repr__(self) -> str:
        return f"<{type(self).__name__}: {self.describe()}>"


class Step(Reference):
    """r = amplitude for t >= t0, else 0; r' = r'' = 0 (the step is not differentiated)."""

    name = "step"

    def __init__(self, amplitude: float = 1.0, t0: float = 0.0) -> None:
        self.amplitude = float(amplitude)
        self.t0 = float(t0)
        super().__init__()

    def expression(self, t: ca.SX) -> ca.SX:
        return ca.if_else(t >= self.t0, self.amplitude, 0.0)

    def describe(self) -> str:
        return f"step {self.amplitude:g} rad at t = {self.t0:g} s"


class Harmonic(Reference):
    """r = offset + amplitude sin(2 pi f t + phase)."""

    name = "harmonic"

    def __init__(self, amplitude: float = 1.0, frequency_hz: float = 0.2, offset: float = 0.0,
                 phase: float = 0.0) -> None:
        self.amplitude = float(amplitude)
        self.frequency_hz = float(frequency_hz)
        self.offset = float(offset)
        self.phase = float(phase)
        super().__init__()

    def expression(self, t: ca.SX) -> ca.SX:
        return self.offset + self.amplitude * ca.sin(2.0 * math.pi * self.frequency_hz * t + self.phase)

    def describe(self) -> str:
        text = f"harmonic {self.amplitude:g} rad at {self.frequency_hz:g} Hz"
        if self.offset:
            text += f", offset {self.offset:g} rad"
        if self.phase:
            text += f", phase {self.phase:g} rad"
        return text


class PeriodicMultiSine(Reference):
    """The paper's "periodic path": r = sum_i a_i sin(2 pi f_i t + phi_i).

    `components` holds (amplitude [rad], frequency [Hz]) or (amplitude, frequency, phase [rad]).
    The default 0.5 sin(2 pi 0.2 t) + 0.25 sin(2 pi 0.5 t) repeats every 10 s and stays in +-0.75 rad.
    """

    name = "periodic"

    def __init__(self, components: Sequence[Sequence[float]] = ((0.5, 0.2), (0.25, 0.5))) -> None:
        parsed = []
        for c in components:
            if len(c) not in (2, 3):
                raise ValueError(f"periodic component {c!r}: give (amplitude, frequency_hz[, phase])")
            parsed.append((float(c[0]), float(c[1]), float(c[2]) if len(c) == 3 else 0.0))
        if not parsed:
            raise ValueError("periodic reference needs at least one component")
        self.components = tuple(parsed)
        super().__init__()

    def expression(self, t: ca.SX) -> ca.SX:
        return sum(a * ca.sin(2.0 * math.pi * f * t + p) for a, f, p in self.components)

    def describe(self) -> str:
        terms = " + ".join(
            f"{a:g} sin(2pi {f:g} t{f' + {p:g}' if p else ''})" for a, f, p in self.components
        )
        return f"periodic {terms}"


class TimeVarying(Reference):
    """The paper's "time-varying path": smooth, non-periodic, starting at rest from 0.

    r = plateau * S(t / ramp_time) + chirp_amplitude * S(t / ramp_time) * sin(phi(t)),
    with S the quintic smoothstep (so r, r', r'' are all 0 at t = 0) and a chirp whose frequency
    f(t) = f0 + (f1 - f0) tanh(t / sweep_time) rises smoothly from f0 and levels off at f1, so the
    path never repeats yet its acceleration stays bounded for any duration. With the defaults
    |r| <= 1.3 rad and |r''| < 3 rad/s^2 (well inside the lever arm's 100 rad/s^2).
    """

    name = "time_varying"

    def __init__(self, plateau: float = 1.0, ramp_time: float = 3.0, chirp_amplitude: float = 0.3,
                 f0_hz: float = 0.05, f1_hz: float = 0.4, sweep_time: float = 10.0) -> None:
        if ramp_time <= 0.0 or sweep_time <= 0.0:
            raise ValueError("ramp_time and sweep_time must be > 0 s")
        self.plateau = float(plateau)
        self.ramp_time = float(ramp_time)
        self.chirp_amplitude = float(chirp_amplitude)
        self.f0_hz = float(f0_hz)
        self.f1_hz = float(f1_hz)
        self.sweep_time = float(sweep_time)
        super().__init__()

    def expression(self, t: ca.SX) -> ca.SX:
        blend = smoothstep5(t / self.ramp_time)
        # phi = 2 pi * integral of f: tanh integrates to T log cosh(t / T)
        phase = 2.0 * math.pi * (
            self.f0_hz * t + (self.f1_hz - self.f0_hz) * self.sweep_time * ca.log(ca.cosh(t / self.sweep_time))
        )
        return blend * (self.plateau + self.chirp_amplitude * ca.sin(phase))

    def describe(self) -> str:
        return (
            f"time-varying: {self.plateau:g} rad plateau over {self.ramp_time:g} s + "
            f"{self.chirp_amplitude:g} rad chirp {self.f0_hz:g}->{self.f1_hz:g} Hz"
        )


class Ramp(Reference):
    """r rises linearly from 0 at t0 to `amplitude` at t0 + ramp_time and stays there.

    r' is amplitude / ramp_time on the ramp and 0 elsewhere (it jumps at both corners), r'' = 0.
    """

    name = "ramp"

    def __init__(self, amplitude: float = 1.0, t0: float = 0.0, ramp_time: float = 1.0) -> None:
        if not ramp_time > 0.0:
            raise ValueError("ramp_time must be > 0 s")
        self.amplitude, self.t0, self.ramp_time = float(amplitude), float(t0), float(ramp_time)
        super().__init__()

    def expression(self, t: ca.SX) -> ca.SX:
        s = ca.fmin(ca.fmax((t - self.t0) / self.ramp_time, 0.0), 1.0)
        return self.amplitude * s

    def describe(self) -> str:
        return f"ramp to {self.amplitude:g} over [{self.t0:g}, {self.t0 + self.ramp_time:g}] s"


class PointToPoint(Reference):
    """A smooth move from `start` to `target` over [t0, t0 + move_time]: the quintic smoothstep.

    r, r' and r'' are continuous, r' and r'' zero at both ends; the largest |r'| is
    1.875 |target - start| / move_time and the largest |r''| 5.77 |target - start| / move_time^2.
    """

    name = "point_to_point"

    def __init__(self, target: float = 1.0, start: float = 0.0, t0: float = 0.0, move_time: float = 1.0) -> None:
        if not move_time > 0.0:
            raise ValueError("move_time must be > 0 s")
        self.target, self.start, self.t0, self.move_time = float(target), float(start), float(t0), float(move_time)
        super().__init__()

    def expression(self, t: ca.SX) -> ca.SX:
        return self.start + (self.target - self.start) * smoothstep5((t - self.t0) / self.move_time)

    def describe(self) -> str:
        return (f"point to point {self.start:g} -> {self.target:g} over [{self.t0:g},"
                f" {self.t0 + self.move_time:g}] s")


class SampledReference(Reference):
    """A reference given by samples (t_i, r_i), e.g. from a CSV file.

    r, r' and r'' are those of a cubic smoothing spline through the samples
    (`scipy.interpolate.make_smoothing_spline`): it minimises sum (r_i - s(t_i))^2 + lam * int s''^2,
    with lam chosen by generalised cross-validation unless `smoothing` gives it. The spline, not
    the raw samples, is the reference (r follows the data to within the smoothing), so its
    derivatives are consistent with r; r'' is piecewise linear. Outside [t_0, t_last] the spline
    is not extrapolated: an experiment must lie inside the samples.
    """

    name = "samples"

    def __init__(self, t: Sequence[float], r: Sequence[float], smoothing: float | None = None,
                 origin: str = "samples") -> None:
        import scipy.interpolate

        t = np.asarray(t, dtype=float)
        r = np.asarray(r, dtype=float)
        if t.ndim != 1 or t.shape != r.shape or len(t) < 5:
            raise ValueError("a sampled reference needs at least 5 samples (t, r)")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise ValueError("a sampled reference needs finite samples")
        if np.any(np.diff(t) <= 0.0):
            raise ValueError("the sample times must increase strictly")
        if smoothing is not None and not smoothing >= 0.0:
            raise ValueError("smoothing must be >= 0")
        self.t_samples, self.r_samples, self.origin = t, r, origin
        self.spline = scipy.interpolate.make_smoothing_spline(t, r, lam=smoothing)
        self.smoothing = smoothing
        self._derivatives = (self.spline, self.spline.derivative(1), self.spline.derivative(2))
        self.function = None  # evaluated by the spline, not a CasADi expression

    @property
    def span(self) -> tuple[float, float]:
        return float(self.t_samples[0]), float(self.t_samples[-1])

    def expression(self, t: ca.SX) -> ca.SX:  # pragma: no cover - not a CasADi expression
        raise NotImplementedError("a sampled reference is evaluated by its spline")

    def sample(self, t: float) -> ReferenceSample:
        r, rd, rdd = self.evaluate(np.array([float(t)]))
        return ReferenceSample(float(r[0]), float(rd[0]), float(rdd[0]))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        lo, hi = self.span
        if t.size and (t.min() < lo - 1e-9 or t.max() > hi + 1e-9):
            raise ValueError(f"{self.describe()}: asked for t in [{t.min():g}, {t.max():g}] s, outside the"
                             f" samples' [{lo:g}, {hi:g}] s")
        return tuple(np.asarray(f(t), dtype=float) for f in self._derivatives)

    def describe(self) -> str:
        lam = "by GCV" if self.smoothing is None else f"lam {self.smoothing:g}"
        return f"{self.origin}: {len(self.t_samples)} samples, cubic smoothing spline ({lam})"


REFERENCES: dict[str, type[Reference]] = {
    "step": Step,
    "ramp": Ramp,
    "harmonic": Harmonic,
    "periodic": PeriodicMultiSine,
    "time_varying": TimeVarying,
    "point_to_point": PointToPoint,
}


def make_reference(name: str, **kwargs) -> Reference:
    """Build a reference by name ("step", "ramp", "harmonic", "periodic", "time_varying",
    "point_to_point"); sampled references are built from their samples (`SampledReference`)."""
    try:
        cls = REFERENCES[name.replace("-", "_")]
    except KeyError:
        raise ValueError(f"unknown reference {name!r}; known: {', '.join(REFERENCES)}") from None
    return cls(**kwargs)
