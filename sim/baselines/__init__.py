"""Baseline controllers the kappa controller is compared with, each a `SampledController`.

- `ModelBasedLaw`: the paper's law with eta from the nominal model, no observer (figs 3-6, 12).
- `NMPC`: nonlinear MPC of appendix 1 (figs 5-6 and the run-time comparison).
- `AdaptiveBackstepping`: tuning-function adaptive backstepping of appendix 2 (fig 13).
- `ArduinoPID`: the Arduino PID library's algorithm, tuned to a comparable bandwidth.
"""

from kappa.sim.baselines.backstepping import AdaptiveBackstepping, matched_gain
from kappa.sim.baselines.model_law import ModelBasedLaw
from kappa.sim.baselines.nmpc import NMPC
from kappa.sim.baselines.pid import ArduinoPID, designed_polynomial, pid_gains
from kappa.sim.baselines.velocity import VelocitySource

__all__ = [
    "AdaptiveBackstepping",
    "ArduinoPID",
    "ModelBasedLaw",
    "NMPC",
    "VelocitySource",
    "designed_polynomial",
    "matched_gain",
    "pid_gains",
]
