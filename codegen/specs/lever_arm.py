"""The paper's lever arm (eq. 46-51): the default spec.

A massless arm pivots at O with point masses m1 at r1 and m2 at r2 on its two sides; a DC motor
applies the torque tau through a belt:

    I_o theta'' + G(theta) = tau,   I_o = m1 r1^2 + m2 r2^2,   G = (m1 g r1 - m2 g r2) cos(theta)

so f = -G / I_o and b = 1 / I_o, with |tau| <= 0.98 N m. The arm lengths r1 and r2 are declared
uncertain by 20 % (the paper's "20 % error in the arm lengths" of figs. 10-13); the masses were
weighed and g is known.
"""

import math

import casadi as ca

from kappa.codegen.spec import PhysicalParameter, PlantSpec, SignalRange, standard_tunables

TORQUE_LIMIT_NM = 0.98


def build() -> PlantSpec:
    theta = ca.SX.sym("theta")
    omega = ca.SX.sym("omega")
    tau = ca.SX.sym("tau")
    m1 = PhysicalParameter("m1", 0.5, "kg", "point mass on the first side of the pivot")
    m2 = PhysicalParameter("m2", 0.6, "kg", "point mass on the second side of the pivot")
    # the paper's figs. 10-13 test the ESO against a 20 % error in the arm lengths
    r1 = PhysicalParameter("r1", 0.14, "m", "distance of m1 from the pivot", uncertainty=0.2)
    r2 = PhysicalParameter("r2", 0.15, "m", "distance of m2 from the pivot", uncertainty=0.2)
    g = PhysicalParameter("g", 9.81, "m/s^2", "gravitational acceleration")
    inertia = m1.symbol * r1.symbol**2 + m2.symbol * r2.symbol**2
    gravity_torque = (m1.symbol * g.symbol * r1.symbol - m2.symbol * g.symbol * r2.symbol) * ca.cos(theta)
    return PlantSpec(
        name="lever_arm",
        doc="Lever arm of Pak et al. (2024), eq. 46-51",
        position=theta,
        velocity=omega,
        torque=tau,
        ode=(omega, (tau - gravity_torque) / inertia),
        physical=(m1, m2, r1, r2, g),
        input_bounds=(-TORQUE_LIMIT_NM, TORQUE_LIMIT_NM),
        ranges={
            "position": SignalRange("position", -math.pi, math.pi, "rad", "arm angle theta"),
            "velocity": SignalRange("velocity", -20.0, 20.0, "rad/s", "arm rate"),
            "acceleration": SignalRange("acceleration", -100.0, 100.0, "rad/s^2", "reference accel"),
            "eta": SignalRange("eta", -100.0, 100.0, "rad/s^2", "lumped perturbation f + d"),
        },
        tunables=standard_tunables(torque_limit=TORQUE_LIMIT_NM),
    )
