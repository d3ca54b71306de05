"""The lever arm with every unit and description replaced by text that breaks naive pasting into
C, Markdown or JSON: comment ends and starts, backslashes (one last, before a newline), quotes,
newlines and other control characters, a trigraph, printf and Jinja syntax, Markdown table pipes,
non-ASCII (a degree sign, a bidi override, an emoji). The model is the lever arm's; only the text
differs, so the generated C must compile exactly as the lever arm's does.
"""

import math

import casadi as ca

from kappa.codegen.spec import PhysicalParameter, PlantSpec, SignalRange, standard_tunables

#: hostile fragments; a test checks each reaches the manifest unchanged
FRAGMENTS = ("*/", "/*", "\\", '"', "\n", "\r\n", "\t", "\x00", "??/", "%s%n", "[[ spec_name ]]", "| x |",
             "\u00b0", "\u202e", "\U0001F600", "#define X", "'")

EVIL = "".join(FRAGMENTS)


def evil(label: str) -> str:
    """`label`, every fragment, and a comment end, a backslash and a newline last."""
    return f"{label} {EVIL} end */ \\\n"


def build() -> PlantSpec:
    theta, omega, tau = ca.SX.sym("theta"), ca.SX.sym("omega"), ca.SX.sym("tau")
    values = {"m1": 0.5, "m2": 0.6, "r1": 0.14, "r2": 0.15, "g": 9.81}
    p = {n: PhysicalParameter(n, v, evil("unit"), evil(n)) for n, v in values.items()}
    s = {n: q.symbol for n, q in p.items()}
    inertia = s["m1"] * s["r1"] ** 2 + s["m2"] * s["r2"] ** 2
    gravity_torque = (s["m1"] * s["g"] * s["r1"] - s["m2"] * s["g"] * s["r2"]) * ca.cos(theta)
    limits = {"position": math.pi, "velocity": 20.0, "acceleration": 100.0, "eta": 100.0}
    tunables = tuple(dataclass_replace(t, unit=evil("unit"), doc=evil(t.name)) for t in standard_tunables(0.98))
    return PlantSpec(
        name="hostile_text",
        doc=evil("doc"),
        position=theta,
        velocity=omega,
        torque=tau,
        ode=(omega, (tau - gravity_torque) / inertia),
        physical=tuple(p.values()),
        input_bounds=(-0.98, 0.98),
        ranges={k: SignalRange(k, -v, v, evil("unit"), evil(k)) for k, v in limits.items()},
        tunables=tunables,
        units={"position": "rad */ \\", "velocity": "rad/s\n\"%d\"", "torque": "N\u00b7m /* ??/"},
    )


def dataclass_replace(obj, **changes):
    import dataclasses

    return dataclasses.replace(obj, **changes)
