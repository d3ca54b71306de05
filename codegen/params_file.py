"""Parameter files: physical parameter values by name, as `kappa identify` writes them.

A parameter file holds values of a spec's physical parameters (identified on a rig, measured, or
taken from a datasheet). An experiment's `parameters = "FILE"` and `kappa generate --params FILE`
apply it as the spec's nominal values (`PlantSpec.with_physical`): the controller's model then uses
them, and the spec's hash changes with them. TOML or JSON, chosen by the file's suffix:

    # parameters of the lever arm on my desk
    format = "kappa-parameters-1"        # required: this layout, version 1
    spec = "lever_arm"                   # optional: the spec (by name) the values are for
    source = "kappa identify, step.mcap" # optional: where the values come from (free text)

    [values]                             # required: name = value, in the spec's units
    r1 = 0.143
    r2 = 0.152

    [units]                              # optional: checked against the spec's units
    r1 = "m"

Only the names given change; every name must be a physical parameter of the spec, every value a
finite number. The layout is small and flat, so it is read and written here with `tomllib` and
`json` (no library would add anything).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from kappa.codegen.errors import SpecError
from kappa.codegen.spec import PlantSpec

FORMAT = "kappa-parameters-1"
KEYS = ("format", "spec", "source", "values", "units")


class ParameterFileError(SpecError):
    """A parameter file that cannot be read or does not fit the spec."""


@dataclass(frozen=True)
class ParameterFile:
    """The content of a parameter file: values [spec units] by parameter name."""

    values: dict[str, float]
    spec: str | None = None
    source: str = ""
    units: dict[str, str] = field(default_factory=dict)

    def check(self, spec: PlantSpec, where: str = "parameter file") -> None:
        """Refuse values for another spec, unknown names or units other than the spec's."""
        if self.spec is not None and self.spec != spec.name:
            raise ParameterFileError(f"{where}: the values are for spec {self.spec!r}, not {spec.name!r}")
        known = {p.name: p for p in spec.physical}
        for name in list(self.values) + list(self.units):
            if name not in known:
                raise ParameterFileError(f"{where}: {name!r} is not a physical parameter of spec {spec.name!r};"
                                         f" allowed: {', '.join(known)}")
        for name, unit in self.units.items():
            if unit != known[name].unit:
                raise ParameterFileError(f"{where}: units.{name} is {unit!r}; the spec's unit is {known[name].unit!r}")

    def apply(self, spec: PlantSpec, where: str = "parameter file") -> PlantSpec:
        """`spec` with these values as its nominal physical values (a new spec, a new hash)."""
        self.check(spec, where)
        return spec.with_physical(self.values)

    def to_data(self) -> dict:
        data: dict = {"format": FORMAT}
        if self.spec is not None:
            data["spec"] = self.spec
        if self.source:
            data["source"] = self.source
        data["values"] = dict(self.values)
        if self.units:
            data["units"] = dict(self.units)
        return data


def parse(data: object, where: str) -> ParameterFile:
    """Check the layout of already-parsed TOML or JSON data (see the module docstring)."""
    if not isinstance(data, dict):
        raise ParameterFileError(f"{where}: expected a table with format and values")
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise ParameterFileError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(KEYS)}")
    if data.get("format") != FORMAT:
        raise ParameterFileError(f"{where}: format must be {FORMAT!r}, got {data.get('format')!r}")
    values = data.get("values")
    if not isinstance(values, dict) or not values:
        raise ParameterFileError(f"{where}: values must be a table of name = number, at least one")
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterFileError(f"{where}: values.{name} = {value!r}; allowed: a finite number")
    for key in ("spec", "source"):
        if key in data and not isinstance(data[key], str):
            raise ParameterFileError(f"{where}: {key} must be a string")
    units = data.get("units", {})
    if not isinstance(units, dict) or not all(isinstance(u, str) for u in units.values()):
        raise ParameterFileError(f"{where}: units must be a table of name = \"unit\"")
    return ParameterFile({k: float(v) for k, v in values.items()}, data.get("spec"), data.get("source", ""),
                         dict(units))


def read(path: Path | str) -> ParameterFile:
    """Read a .toml or .json parameter file; ParameterFileError names the file and the problem."""
    path = Path(path)
    where = f"parameter file {path}"
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterFileError(f"{where}: cannot read it ({exc.strerror or exc})") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise ParameterFileError(f"{where}: not valid {'JSON' if path.suffix.lower() == '.json' else 'TOML'}:"
                                 f" {exc}") from None
    return parse(data, where)


def dumps_toml(content: ParameterFile) -> str:
    """TOML text of a parameter file (the layout is flat: strings and numbers only)."""
    def quote(text: str) -> str:
        return json.dumps(text)  # a JSON string is a valid TOML basic string

    data = content.to_data()
    lines = [f"format = {quote(FORMAT)}"]
    for key in ("spec", "source"):
        if key in data:
            lines.append(f"{key} = {quote(data[key])}")
    for table in ("values", "units"):
        if table in data:
            lines += ["", f"[{table}]"]
            for name, value in data[table].items():
                text = repr(float(value)) if table == "values" else quote(value)
                lines.append(f"{quote(name)} = {text}")
    return "\n".join(lines) + "\n"


def write(path: Path | str, content: ParameterFile) -> Path:
    """Write a parameter file (.json or TOML by suffix) through a temporary name and a rename."""
    path = Path(path)
    text = json.dumps(content.to_data(), indent=2) + "\n" if path.suffix.lower() == ".json" else dumps_toml(content)
    parse(json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text), str(path))
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text)
    tmp.replace(path)
    return path
