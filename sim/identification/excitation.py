"""A safe excitation for identification, designed from the spec alone.

The board's own periodic reference (reference_mode 2) is a two-tone multi-sine,
r = A/2 sin(2 pi f t) + A/4 sin(2 pi 2.5 f t) (firmware/src/reference.c); it runs on the board, so
the excitation does not depend on the link's timing. The design chooses A and f:

- amplitude: the reference's peak 3/4 A stays within POSITION_SHARE of the position range's
  half-width about 0 (the arm moves well inside its range, and cos/sin terms of the drift see
  different angles), smaller (AMPLITUDE_STEPS) where the drift alone would need the torque;
- frequency: the highest f for which, along the reference, the nominal model's torque
  (r'' - f_nom(r, r')) / b_nom stays within TORQUE_SHARE of the identification torque limit, the
  velocity within VELOCITY_SHARE of its range, and f below a third of the closed loop's natural
  frequency sqrt(2) / h (the loop follows it) and below a twentieth of the frame rate.

The law runs conservatively meanwhile: prediction time h = PREDICTION_FACTOR times the spec's
default (smaller gains, smoother torque), and a torque limit of LIMIT_SHARE of the spec's.
Every failsafe of the board stays as it is (heartbeat, range and NaN faults).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from kappa.codegen.spec import PlantSpec
from kappa.sim.identification.record import IdentificationError
from kappa.sim.references import PeriodicMultiSine

POSITION_SHARE = 0.3
VELOCITY_SHARE = 0.25
TORQUE_SHARE = 0.7
LIMIT_SHARE = 0.6
PREDICTION_FACTOR = 1.5
#: amplitudes tried, as shares of the position budget, until the nominal torque fits
AMPLITUDE_STEPS = (1.0, 0.7, 0.5, 0.35, 0.25, 0.18, 0.12)
PERIODIC_RATIO = 2.5       # REFERENCE_PERIODIC_RATIO of firmware/src/reference.h


@dataclass(frozen=True)
class Excitation:
    """The reference (board parameters reference_*) and the law's setting for the run."""

    amplitude: float          # reference_amplitude [position unit]
    frequency_hz: float       # reference_frequency [Hz]
    prediction_time: float    # [s]
    torque_limit: float       # [torque unit]
    predicted_torque: float   # peak nominal-model torque along the reference [torque unit]

    def board_settings(self) -> dict[str, float]:
        """Tunables to set on the board before arming, in order."""
        return {"reference_mode": 2, "reference_amplitude": self.amplitude,
                "reference_frequency": self.frequency_hz, "prediction_time": self.prediction_time,
                "torque_limit": self.torque_limit}

    def reference(self) -> PeriodicMultiSine:
        """The same reference as sim.references (what the board's mode 2 plays)."""
        a, f = self.amplitude, self.frequency_hz
        return PeriodicMultiSine(((0.5 * a, f), (0.25 * a, PERIODIC_RATIO * f)))

    def describe(self) -> str:
        return (f"periodic multi-sine, amplitude {self.amplitude:.3g}, base frequency {self.frequency_hz:.3g} Hz;"
                f" law with h = {self.prediction_time:.3g} s, torque limit {self.torque_limit:.3g}"
                f" (nominal model's peak torque {self.predicted_torque:.3g})")


def _clip(tunable, value: float) -> float:
    return min(max(value, tunable.min), tunable.max)


def design_excitation(spec: PlantSpec, frame_period_s: float | None = None) -> Excitation:
    """The excitation of the module docstring for `spec` (frame period: telemetry's, for the
    frequency cap; default 5 control periods)."""
    ts = spec.tunable("sample_time").default
    frame = frame_period_s or 5 * ts
    limit_t = spec.tunable("torque_limit")
    limit = _clip(limit_t, LIMIT_SHARE * limit_t.default)
    h = _clip(spec.tunable("prediction_time"), PREDICTION_FACTOR * spec.tunable("prediction_time").default)
    pos = spec.ranges["position"]
    half = min(abs(pos.max), abs(pos.min)) if pos.min < 0.0 < pos.max else 0.0
    if half <= 0.0:
        raise IdentificationError(f"{spec.label}: the position range [{pos.min:g}, {pos.max:g}] does not contain 0,"
                                  " where the board's reference is centred")
    amplitude = _clip(spec.tunable("reference_amplitude"), POSITION_SHARE * half / 0.75)
    vel = spec.ranges["velocity"]
    v_max = VELOCITY_SHARE * min(abs(vel.min), abs(vel.max))
    f_cap = min(math.sqrt(2.0) / h / (2 * math.pi) / 3.0, 1.0 / frame / 20.0, spec.tunable("reference_frequency").max)

    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    f_nom = ca.Function("f_nom", [x, v], [spec.nominal_drift(x, v)])
    b_nom = spec.b_nominal

    def peak_torque(amplitude: float, f_hz: float) -> tuple[float, float]:
        ref = PeriodicMultiSine(((0.5 * amplitude, f_hz), (0.25 * amplitude, PERIODIC_RATIO * f_hz)))
        t = np.linspace(0.0, 2.0 / f_hz, 2001)      # the pattern repeats every 2 / f
        r, rd, rdd = ref.evaluate(t)
        drift = np.asarray(f_nom.map(len(t))(r.reshape(1, -1), rd.reshape(1, -1))).ravel()
        return float(np.max(np.abs((rdd - drift) / b_nom))), float(np.max(np.abs(rd)))

    best = None
    for shrink in AMPLITUDE_STEPS:        # a plant whose drift needs the torque gets a smaller amplitude
        for f_hz in np.geomspace(f_cap, f_cap / 20.0, 60):
            torque, speed = peak_torque(shrink * amplitude, float(f_hz))
            if torque <= TORQUE_SHARE * limit and speed <= v_max:
                best = (shrink * amplitude, float(f_hz), torque)
                break
        if best is not None:
            break
    if best is None:
        raise IdentificationError(
            f"{spec.label}: no safe excitation: even {AMPLITUDE_STEPS[-1] * amplitude:.3g} at {f_cap / 20:.3g} Hz"
            f" needs more than {100 * TORQUE_SHARE:g} % of the identification torque limit {limit:g} by the nominal"
            " model (the drift alone may exceed it)")
    amplitude, f_hz, torque = best
    return Excitation(round(amplitude, 4), round(f_hz, 4), h, limit, torque)
