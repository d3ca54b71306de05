"""The generated C's float API as a `sim.interfaces.SampledController`: what SIL runs.

Both C back ends (float and fixed point) export the same float entry points:
kappa_state_init(state, y0), kappa_step(state, derived, in, out) with `in` = y, gyro, r, rd, rdd
and `out` = u, u_unc, xh1..xh3, and kappa_reduction_factor(u, u_unc, derived) (eq. 22, outside
the step). `GeneratedStep` calls them through ctypes; host.sil and host.sil_fixed load the
library and set the parameters.
"""

from __future__ import annotations

from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample, kappa_extras


class GeneratedStep:
    """reset/step over a loaded library.

    The class that mixes it in sets `spec`, `_lib` (the ctypes library), `state` and `derived`
    (its C structs) and `_input`, `_output` (5 ctypes floats each).
    """

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self._lib.kappa_state_init(self.state, measurement.position)

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        gyro = measurement.gyro if measurement.gyro is not None else 0.0
        i = self._input
        i[0], i[1], i[2], i[3], i[4] = measurement.position, gyro, reference.r, reference.rd, reference.rdd
        out = self._output
        u = self._lib.kappa_step(self.state, self.derived, i, out)
        kappa = self._lib.kappa_reduction_factor(out[0], out[1], self.derived)
        return ControlOutput(torque=float(u), kappa=float(kappa),
                             extras=kappa_extras(out[1], out[2:5], self.spec.b_nominal))
