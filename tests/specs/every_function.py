"""A test plant whose model calls every generated float32 function the lever arm and the pendulum
do not: atan, sinh, cosh, log, asin and acos (codegen/float_functions.py). Not a physical
system: a spring that stiffens (sinh / cosh), an arctan friction, a symmetric drag log(cosh),
and a crank's asin / acos, so a model-assisted law evaluates all of them every step.

    J phi'' = tau - F_c atan(phi'/v_s) - k sinh(phi)/cosh(phi/2) - d log(cosh(phi'))
              - m g l asin(sin(phi)/2) + e (acos(cos(phi)/2) - pi/2)
"""

import math

import casadi as ca

from kappa.codegen.spec import PhysicalParameter, PlantSpec, SignalRange, standard_tunables


def build() -> PlantSpec:
    phi, phi_dot, tau = ca.SX.sym("phi"), ca.SX.sym("phi_dot"), ca.SX.sym("tau")
    j = PhysicalParameter("J", 0.02, "kg m^2", "inertia")
    fc = PhysicalParameter("F_c", 0.02, "N m", "arctan friction torque")
    vs = PhysicalParameter("v_s", 0.1, "rad/s", "speed scale of the friction")
    k = PhysicalParameter("k", 0.05, "N m", "spring torque scale")
    d = PhysicalParameter("d", 0.001, "N m", "drag torque scale")
    mgl = PhysicalParameter("mgl", 0.1, "N m", "crank gravity torque")
    e = PhysicalParameter("e", 0.01, "N m", "crank offset torque")
    s = {p.name: p.symbol for p in (j, fc, vs, k, d, mgl, e)}
    torque = (tau - s["F_c"] * ca.atan(phi_dot / s["v_s"]) - s["k"] * ca.sinh(phi) / ca.cosh(0.5 * phi)
              - s["d"] * ca.log(ca.cosh(phi_dot)) - s["mgl"] * ca.asin(0.5 * ca.sin(phi))
              + s["e"] * (ca.acos(0.5 * ca.cos(phi)) - math.pi / 2))
    return PlantSpec(
        name="every_function",
        doc="Test plant calling atan, sinh, cosh, log, asin and acos",
        position=phi,
        velocity=phi_dot,
        torque=tau,
        ode=(phi_dot, torque / s["J"]),
        physical=(j, fc, vs, k, d, mgl, e),
        input_bounds=(-1.0, 1.0),
        ranges={
            "position": SignalRange("position", -math.pi, math.pi, "rad", "angle"),
            "velocity": SignalRange("velocity", -20.0, 20.0, "rad/s", "rate"),
            "acceleration": SignalRange("acceleration", -200.0, 200.0, "rad/s^2", "reference accel"),
            "eta": SignalRange("eta", -200.0, 200.0, "rad/s^2", "lumped perturbation f + d"),
        },
        tunables=standard_tunables(torque_limit=1.0, prediction_time=0.15, observer_eps=0.02),
    )
