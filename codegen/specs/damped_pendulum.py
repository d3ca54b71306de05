"""A second plant that is not the lever arm: a pendulum with viscous and Coulomb friction.

    J phi'' = -m g l sin(phi) - c phi' - F_c tanh(phi' / v_s) + tau

The Coulomb term is smoothed with tanh so the ODE stays differentiable for the NMPC baseline;
b = 1 / J. It exists to show that nothing in the toolchain is special to the lever arm.
Declared uncertain: the bob mass (10 %, a bob with a clamp), the rod length (5 %, to the bob's
centre of mass) and both frictions (50 %: friction is never known better).
"""

import math

import casadi as ca

from kappa.codegen.spec import PhysicalParameter, PlantSpec, SignalRange, standard_tunables


def build() -> PlantSpec:
    phi = ca.SX.sym("phi")
    phi_dot = ca.SX.sym("phi_dot")
    tau = ca.SX.sym("tau")
    m = PhysicalParameter("m", 0.3, "kg", "bob mass", uncertainty=0.1)
    l = PhysicalParameter("l", 0.25, "m", "rod length", uncertainty=0.05)
    c = PhysicalParameter("c", 0.01, "N m s/rad", "viscous friction", uncertainty=0.5)
    fc = PhysicalParameter("F_c", 0.02, "N m", "Coulomb friction torque", uncertainty=0.5)
    vs = PhysicalParameter("v_s", 0.05, "rad/s", "smoothing speed of the Coulomb term")
    g = PhysicalParameter("g", 9.81, "m/s^2", "gravitational acceleration")
    inertia = m.symbol * l.symbol**2
    friction = c.symbol * phi_dot + fc.symbol * ca.tanh(phi_dot / vs.symbol)
    accel = (tau - m.symbol * g.symbol * l.symbol * ca.sin(phi) - friction) / inertia
    return PlantSpec(
        name="damped_pendulum",
        doc="Pendulum with viscous and smoothed Coulomb friction",
        position=phi,
        velocity=phi_dot,
        torque=tau,
        ode=(phi_dot, accel),
        physical=(m, l, c, fc, vs, g),
        input_bounds=(-1.0, 1.0),
        ranges={
            "position": SignalRange("position", -math.pi, math.pi, "rad", "pendulum angle"),
            "velocity": SignalRange("velocity", -30.0, 30.0, "rad/s", "pendulum rate"),
            "acceleration": SignalRange("acceleration", -200.0, 200.0, "rad/s^2", "reference accel"),
            "eta": SignalRange("eta", -200.0, 200.0, "rad/s^2", "lumped perturbation f + d"),
        },
        tunables=standard_tunables(torque_limit=1.0, prediction_time=0.15, observer_eps=0.02),
    )
