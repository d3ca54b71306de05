"""The kappa controller (law + ESO) as a SampledController, evaluated by the spec's CasADi step.

This is the Python reference every generated back end (float C, fixed-point C, firmware) is
compared against.
"""

from __future__ import annotations

import numpy as np

from codegen.controller import Controller, ControllerOptions
from codegen.spec import PlantSpec
from sim.interfaces import ControlOutput, Measurement, ReferenceSample


class KappaController:
    """Observer-based constrained predictive law, one `Controller.step` call per sample."""

    def __init__(
        self,
        spec: PlantSpec,
        tunables: dict[str, float] | None = None,
        options: ControllerOptions | None = None,
        label: str = "kappa",
    ) -> None:
        self.controller = Controller(spec, options)
        self.tunables = spec.tunable_values(tunables)
        self.derived = self.controller.derived_values(self.tunables)
        self.sample_time = self.tunables["sample_time"]
        self.label = label
        self._step = self.controller.step
        self.state = self.controller.initial_state()

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self.state = self.controller.initial_state(measurement.position)

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        gyro = measurement.gyro if measurement.gyro is not None else 0.0
        u, kappa, state_next, u_unc, estimate = self._step(
            self.state, measurement.position, gyro, reference.r, reference.rd, reference.rdd, self.derived
        )
        self.state = np.array(state_next).ravel()
        xh = np.array(estimate).ravel()
        return ControlOutput(
            torque=float(u),
            kappa=float(kappa),
            extras={"u_unc": float(u_unc), "xh1": xh[0], "xh2": xh[1], "xh3": xh[2]},
        )
