"""A record as a board would send it, from the Python closed loop (no board): for checking the fit
against a known truth fast, and for trying an excitation before running it.

The law (sim.kappa_controller, the generated controller in Python) runs under the excitation's
setting against a true plant (sim.plant.PlantModel, whose parameters may differ from the spec's)
with a quantising encoder; every `decimation`-th control period becomes a frame with the angle
the law read and the torque it applied, as the board's telemetry carries them. There is no motor
(the torque is applied as commanded) and no delay.
"""

from __future__ import annotations

import math

from kappa.codegen.spec import PlantSpec
from kappa.sim.identification.excitation import Excitation, design_excitation
from kappa.sim.identification.record import Record
from kappa.sim.kappa_controller import KappaController
from kappa.sim.plant import PlantModel
from kappa.sim.sensors import Encoder, SensorSuite
from kappa.sim.simulate import Trace, simulate


def closed_loop_trace(spec: PlantSpec, plant: PlantModel, duration_s: float, excitation: Excitation | None = None,
                      resolution_rad: float = math.radians(0.3)) -> Trace:
    """The closed loop at every control period (see the module docstring)."""
    excitation = excitation or design_excitation(spec)
    tunables = {"prediction_time": excitation.prediction_time, "torque_limit": excitation.torque_limit}
    return simulate(KappaController(spec, tunables), plant, excitation.reference(), duration_s,
                    SensorSuite(Encoder(resolution_rad)))


def closed_loop_record(spec: PlantSpec, plant: PlantModel, duration_s: float, excitation: Excitation | None = None,
                       resolution_rad: float = math.radians(0.3), decimation: int = 5) -> Record:
    """Frames of `closed_loop_trace` every `decimation` periods, as a Record."""
    excitation = excitation or design_excitation(spec)
    tr = closed_loop_trace(spec, plant, duration_s, excitation, resolution_rad)
    d = int(decimation)
    return Record.from_samples(tr.t[::d], tr.y[::d], tr.u[::d], substeps=d, kappa=tr.kappa[::d],
                               torque_limit=excitation.torque_limit, resolution=resolution_rad,
                               source=f"simulation of {plant.describe()}")
