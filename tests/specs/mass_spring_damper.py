"""A test plant in metres and newtons: a cart on a spring with viscous damping, pushed by a force.

    m x'' = F - c x' - k x,      so f = -(c x' + k x) / m and b = 1 / m

Not among the built-in examples: it exists to show that an experiment, its plots, tables and
JSON, the generated C and the firmware all work in the spec's own units (m, m/s, N), for a
linear plant whose position range is +-0.1 m (a desk linear stage). Declared uncertain: the
mass (10 %), the damping (30 %) and the stiffness (20 %).
"""

import casadi as ca

from kappa.codegen.spec import PhysicalParameter, PlantSpec, SignalRange, Tunable

FORCE_LIMIT_N = 5.0


def build() -> PlantSpec:
    x, v, force = ca.SX.sym("x"), ca.SX.sym("v"), ca.SX.sym("F")
    m = PhysicalParameter("m", 0.5, "kg", "moving mass", uncertainty=0.1)
    c = PhysicalParameter("c", 2.0, "N s/m", "viscous damping", uncertainty=0.3)
    k = PhysicalParameter("k", 20.0, "N/m", "spring stiffness", uncertainty=0.2)
    accel = (force - c.symbol * v - k.symbol * x) / m.symbol
    return PlantSpec(
        name="mass_spring",
        doc="Cart on a spring with viscous damping (metres and newtons)",
        position=x,
        velocity=v,
        torque=force,
        ode=(v, accel),
        physical=(m, c, k),
        input_bounds=(-FORCE_LIMIT_N, FORCE_LIMIT_N),
        ranges={
            "position": SignalRange("position", -0.1, 0.1, "m", "cart position"),
            "velocity": SignalRange("velocity", -1.0, 1.0, "m/s", "cart velocity"),
            "acceleration": SignalRange("acceleration", -20.0, 20.0, "m/s^2", "reference acceleration"),
            "eta": SignalRange("eta", -50.0, 50.0, "m/s^2", "lumped perturbation f + d"),
        },
        tunables=(
            Tunable("prediction_time", 0.1, 0.02, 1.0, "s", "prediction time h of eq. 10"),
            Tunable("observer_eps", 0.02, 0.005, 0.5, "s", "ESO time constant eps"),
            Tunable("torque_limit", FORCE_LIMIT_N, 0.0, FORCE_LIMIT_N, "N", "symmetric force limit"),
            Tunable("control_weight", 0.0, 0.0, 10.0, "m^2/N^2", "weight w on u^2 in J"),
            Tunable("sample_time", 0.002, 0.001, 0.02, "s", "control period Ts"),
            Tunable("reference_mode", 0, 0, 3, "", "on-board reference: 0 step, 1 harmonic, 2 multi-sine, 3 streamed",
                    kind="int"),
            Tunable("reference_amplitude", 0.03, -0.1, 0.1, "m", "step height or sine amplitude on board"),
            Tunable("reference_frequency", 0.5, 0.0, 5.0, "Hz", "base frequency of the on-board reference"),
        ),
        units={"position": "m", "velocity": "m/s", "torque": "N"},
    )
