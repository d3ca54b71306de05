"""What the controller's quantities are and in which units: one table for every generated comment.

The float and the fixed-point back end describe the same ESO state, inputs, outputs and derived
constants in their headers and sources; they take the words and the units from here, with the
units resolved from the spec (`units`), so a header and a source never disagree about, say, the
third ESO state (eta / b, in torque units: codegen.observer).
"""

from __future__ import annotations

from dataclasses import dataclass

from kappa.codegen.c_format import c_comment
from kappa.codegen.spec import PlantSpec


@dataclass(frozen=True)
class Quantity:
    """name: the field or C name; doc: what it is; dimension: a key of `units` ("" for none)."""

    name: str
    doc: str
    dimension: str = ""

    def unit(self, spec: PlantSpec) -> str:
        return units(spec).get(self.dimension, self.dimension) if self.dimension else ""

    def with_unit(self, spec: PlantSpec, text: str | None = None) -> str:
        """`text` (default: doc) followed by " [unit]" when the quantity has one."""
        unit = self.unit(spec)
        text = self.doc if text is None else text
        return f"{text} [{unit}]" if unit else text


def units(spec: PlantSpec) -> dict[str, str]:
    """Unit strings by dimension: the spec's position, velocity and torque units, and what
    follows from them (acceleration, the gains of eq. 12, time)."""
    pos, vel, torque = spec.units["position"], spec.units["velocity"], spec.units["torque"]
    accel = f"{pos}/s^2" if vel.endswith("/s") else f"{vel}/s"
    return {
        "position": pos, "velocity": vel, "acceleration": accel, "torque": torque, "time": "s",
        "torque_per_position": f"{torque}/{pos}",
        "torque_per_velocity": f"{torque} s/{pos}",
        "torque_per_acceleration": f"{torque} s^2/{pos}",
    }


#: the ESO state (and estimate) elements; the third is eta / b, in torque units
STATE = (
    Quantity("x1", "position", "position"),
    Quantity("x2", "velocity", "velocity"),
    Quantity("x3", "eta / b", "torque"),
)
#: one sample's measurement and reference (kappa_input_t, in this order)
INPUTS = (
    Quantity("y", "measured position", "position"),
    Quantity("gyro", "measured velocity", "velocity"),
    Quantity("r", "reference position", "position"),
    Quantity("rd", "reference velocity", "velocity"),
    Quantity("rdd", "reference acceleration", "acceleration"),
)


def state_units(spec: PlantSpec) -> str:
    """"position [rad], velocity [rad/s], eta / b [N m]": the three ESO state elements."""
    return ", ".join(q.with_unit(spec) for q in STATE)


#: derived constants by name, or by name prefix (ending in _): what they are
DERIVED = {
    "law_k_e": Quantity("law_k_e", "2 / (b h^2): gain on e = y - r (eq. 12)", "torque_per_position"),
    "law_k_v": Quantity("law_k_v", "2 / (b h): gain on x2 - r' (eq. 12)", "torque_per_velocity"),
    "law_k_a": Quantity("law_k_a", "1 / b: gain on r'' (eq. 12; eta / b is the ESO's third state)",
                        "torque_per_acceleration"),
    "law_kappa_w": Quantity("law_kappa_w", "1 / (1 + 4 w / (h^4 b^2)) (eq. 11)"),
    "u_lo": Quantity("u_lo", "lower torque bound max(U_min, -limit) (eq. 21)", "torque"),
    "u_hi": Quantity("u_hi", "upper torque bound min(U_max, limit) (eq. 21)", "torque"),
    "obs_ts": Quantity("obs_ts", "ESO discretisation constant (eq. 41-45)", "time"),
    "obs_half_ts": Quantity("obs_half_ts", "ESO discretisation constant (eq. 41-45)", "time"),
    "obs_": Quantity("obs_", "ESO discretisation constant (eq. 41-45)"),
}


def derived(name: str) -> Quantity:
    """What a derived constant is (`DERIVED`, by name or name prefix)."""
    if name in DERIVED:
        return DERIVED[name]
    for prefix, q in DERIVED.items():
        if prefix.endswith("_") and name.startswith(prefix):
            return Quantity(name, q.doc, q.dimension)
    return Quantity(name, "derived constant")


#: the float API's outputs besides the estimate (kappa_output_t)
OUTPUTS = (
    Quantity("u", "applied torque", "torque"),
    Quantity("u_unc", "unconstrained torque", "torque"),
)
_INPUT_NOTES = {"gyro": " (read only if KAPPA_VELOCITY_FROM_GYRO)"}
_OUTPUT_NOTES = {"u": ", inside [u_lo, u_hi] (eq. 21)", "u_unc": " (eq. 12)"}


def float_api_context(spec: PlantSpec) -> dict:
    """The field lines of the float API's structs (kappa_api.h.j2: kappa_input_t, kappa_output_t),
    which both back ends' headers declare: the same words and units in either."""
    def field(ctype: str, name: str, width: int, comment: str) -> str:
        return f"{ctype} {name};".ljust(width) + f"/* {c_comment(comment)} */"

    inputs = [field("float", q.name, 14, q.with_unit(spec) + _INPUT_NOTES.get(q.name, "")) for q in INPUTS]
    outputs = [field("float", q.name, 15, q.with_unit(spec) + _OUTPUT_NOTES.get(q.name, "")) for q in OUTPUTS]
    outputs.append(field("float", "xh[3]", 15, f"ESO estimate the law used at this sample: {state_units(spec)}"))
    return {"api_input_fields": inputs, "api_output_fields": outputs, "state_units": c_comment(state_units(spec))}
