"""kappa_manifest.json: what the generated C contains, for the host (tables, telemetry, checks).

The manifest is the readable JSON between the Python description and the C (as acados keeps one):
spec identity (name, SHA-256 hash and the 32-bit hash the firmware reports), generator version,
the parameter table in id order (the ids of `kappa_param_set`), the derived constants, the
telemetry fields the firmware streams, the options the C was generated for and a SHA-256 of each
generated C file. `dumps` is deterministic (fixed key order, repr floats, trailing newline).
"""

from __future__ import annotations

import binascii
import hashlib
import json
from typing import Mapping

from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.spec import PlantSpec

MANIFEST_VERSION = 1


def telemetry_fields(spec: PlantSpec) -> list[dict]:
    """The telemetry record the firmware sends once per sample, in wire order.

    type is the wire type (little-endian); a value on the wire times `scale` is the value in `unit`.
    """
    pos, vel, torque = spec.units["position"], spec.units["velocity"], spec.units["torque"]
    accel = f"{pos}/s^2" if vel.endswith("/s") else f"{vel}/s"
    rows = [
        ("t_ms", "uint32", "ms", "time since the controller started"),
        ("y", "float32", pos, "measured position"),
        ("gyro", "float32", vel, "rate gyro reading (0 unless gyro_enable, and while the gyro fails)"),
        ("r", "float32", pos, "reference position"),
        ("u", "float32", torque, "applied torque (eq. 21, always inside the bounds)"),
        ("u_unc", "float32", torque, "unconstrained torque (eq. 12)"),
        ("kappa", "float32", "", "reduction factor u / u_unc (eq. 22)"),
        ("xh1", "float32", pos, "ESO estimate of the position"),
        ("xh2", "float32", vel, "ESO estimate of the velocity"),
        ("xh3", "float32", accel, "ESO estimate of the lumped perturbation eta (sent as eta / b in "
         f"{torque}; scale b)"),
        ("step_cycles", "uint16", "cycles", "CPU cycles of the last kappa_step (16 MHz)"),
        ("overruns", "uint16", "", "control periods missed since start"),
        ("torque_delivered", "float32", torque, "torque the motor delivers at the duty sent and the ESO's rate "
         "(firmware/src/motor.c, sim/motor.py)"),
        ("duty_saturated", "uint8", "", "1: the motor limited the torque this period (what it can deliver at "
         "that rate and supply was the active bound of eq. 21, or the duty was clipped)"),
    ]
    # the controller keeps the third ESO state as eta / b (codegen.observer); scale restores eta
    scales = {"xh3": spec.b_nominal}
    return [{"id": i, "name": n, "type": t, "unit": u, "scale": scales.get(n, 1.0), "doc": d}
            for i, (n, t, u, d) in enumerate(rows)]


def telemetry_hash(fields: list[dict]) -> int:
    """CRC-16 (CCITT, as binascii.crc_hqx) of the telemetry layout: names, wire types, units and
    scales in wire order. HELLO carries the firmware's copy, so a host reading the record with
    another layout or other units (a board built by another generator) refuses it."""
    text = ";".join(f"{f['name']}:{f['type']}:{f['unit']}:{float(f['scale'])!r}" for f in fields)
    return binascii.crc_hqx(text.encode(), 0xFFFF)


def parameter_table(spec: PlantSpec) -> list[dict]:
    """The tunables in id order, as `kappa_param_set` numbers them; `armed` is the arm-time class
    the firmware enforces (codegen.protocol.ARMED)."""
    return [
        {"id": i, "name": t.name, "unit": t.unit, "kind": t.kind, "armed": t.armed, "type": "float32",
         "min": float(t.min), "max": float(t.max), "default": float(t.default), "doc": t.doc}
        for i, t in enumerate(spec.tunables)
    ]


def version_code(version: str) -> int:
    """major << 8 | minor of "major.minor.patch": the generator version as HELLO carries it."""
    major, minor = (int(part) for part in version.split(".")[:2])
    return major << 8 | minor


def build_manifest(spec: PlantSpec, options: ControllerOptions, controller: Controller, *, numeric: str,
                   generator: str, generator_version: str, files: Mapping[str, str]) -> dict:
    lo, hi = spec.input_bounds
    return {
        "manifest_version": MANIFEST_VERSION,
        "generator": {"name": generator, "version": generator_version},
        "spec": {"name": spec.name, "doc": spec.doc, "hash": spec.hash, "hash32": spec.hash32,
                 "hash32_hex": f"0x{spec.hash32:08X}"},
        "numeric": numeric,
        "options": options.to_json(),
        "units": dict(spec.units),
        "input_bounds": {"min": float(lo), "max": float(hi), "unit": spec.units["torque"]},
        "ranges": {name: {"min": float(r.min), "max": float(r.max), "unit": r.unit}
                   for name, r in sorted(spec.ranges.items())},
        "parameters": parameter_table(spec),
        "derived": list(controller.derived_names),
        "telemetry": telemetry_fields(spec),
        "telemetry_hash": telemetry_hash(telemetry_fields(spec)),
        "files": {name: hashlib.sha256(text.encode()).hexdigest() for name, text in sorted(files.items())},
    }


def dumps(manifest: dict) -> str:
    return json.dumps(manifest, indent=2, sort_keys=False, ensure_ascii=True) + "\n"


def load(path) -> dict:
    with open(path) as f:
        return json.load(f)
