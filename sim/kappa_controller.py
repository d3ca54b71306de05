"""The kappa controller (law + ESO) as a SampledController, evaluated by the spec's CasADi step.

This is the Python reference every generated back end (float C, fixed-point C, firmware) is
compared against. The step is called through CasADi's buffer interface: a plain Function call
spends ~70 us converting its seven arguments, the buffer call well under 1 us.
"""

from __future__ import annotations

import numpy as np

from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.spec import PlantSpec
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample, kappa_extras


class KappaController:
    """Observer-based constrained predictive law, one `Controller.step` evaluation per sample."""

    def __init__(
        self,
        spec: PlantSpec,
        tunables: dict[str, float] | None = None,
        options: ControllerOptions | None = None,
        label: str = "kappa",
    ) -> None:
        self.controller = Controller(spec, options)
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        self.label = label
        derived = self.controller.derived_values(self.tunables)
        # argument buffers in STEP_INPUTS order: state, y, gyro, r, rd, rdd, derived
        self._state = self.controller.initial_state()
        self._scalars = [np.zeros(1) for _ in range(5)]
        self._derived = np.ascontiguousarray(derived, dtype=float)
        # result buffers in STEP_OUTPUTS order: u, kappa, state_next, u_unc, estimate
        self._u, self._kappa, self._u_unc = np.zeros(1), np.zeros(1), np.zeros(1)
        self._next, self._estimate = np.zeros(3), np.zeros(3)
        self._buffer, self._trigger = self.controller.step.buffer()
        for i, arr in enumerate([self._state, *self._scalars, self._derived]):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate([self._u, self._kappa, self._next, self._u_unc, self._estimate]):
            self._buffer.set_res(i, memoryview(arr))

        self._bound_slots = (self.controller.derived_names.index("u_lo"),
                             self.controller.derived_names.index("u_hi"))
        self._declared = (float(derived[self._bound_slots[0]]), float(derived[self._bound_slots[1]]))

    def declared_torque_bounds(self) -> tuple[float, float]:
        """[u_lo, u_hi] of eq. 21 from the spec and the tunables [N m]."""
        return self._declared

    def set_torque_bounds(self, lo: float, hi: float) -> None:
        """The bounds of eq. 21 for the next steps (sim.motor_drive: inside the declared ones)."""
        self._derived[self._bound_slots[0]] = lo
        self._derived[self._bound_slots[1]] = hi

    @property
    def state(self) -> np.ndarray:
        """The stored ESO prior for the next sample."""
        return self._state.copy()

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self._state[:] = self.controller.initial_state(measurement.position)

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        y, gyro, r, rd, rdd = self._scalars
        y[0] = measurement.position
        gyro[0] = measurement.gyro if measurement.gyro is not None else 0.0
        r[0], rd[0], rdd[0] = reference.r, reference.rd, reference.rdd
        self._trigger()
        self._state[:] = self._next
        return ControlOutput(
            torque=float(self._u[0]),
            kappa=float(self._kappa[0]),
            extras=kappa_extras(self._u_unc[0], self._estimate, self.controller.b),
        )
