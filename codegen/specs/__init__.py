"""Built-in plant specs, and loading a user's spec from a Python file.

A spec module defines `build() -> PlantSpec`. Built-ins are addressed by module name
(`lever_arm`, `damped_pendulum`); anything else is taken as a path to a `.py` file.
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

from kappa.codegen.errors import SpecError
from kappa.codegen.spec import PlantSpec

DEFAULT_SPEC = "lever_arm"
BUILTIN_SPECS = ("lever_arm", "damped_pendulum")


def load_spec(name_or_path: str = DEFAULT_SPEC) -> PlantSpec:
    """Build and validate a spec by built-in name or from a file defining `build()`."""
    if name_or_path in BUILTIN_SPECS:
        module = importlib.import_module(f"kappa.codegen.specs.{name_or_path}")
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise SpecError(
                f"no spec {name_or_path!r}: not a built-in ({', '.join(BUILTIN_SPECS)}) nor a file"
            )
        module_spec = importlib.util.spec_from_file_location(f"kappa_user_spec_{path.stem}", path)
        module = importlib.util.module_from_spec(module_spec)
        try:
            module_spec.loader.exec_module(module)
        except Exception as exc:  # a user's file: report, do not crash
            raise SpecError(f"spec file {path}: {type(exc).__name__}: {exc}") from exc
    build = getattr(module, "build", None)
    if build is None:
        raise SpecError(f"spec {name_or_path!r} defines no build() function")
    spec = build()
    if not isinstance(spec, PlantSpec):
        raise SpecError(f"spec {name_or_path!r}: build() returned {type(spec).__name__}, not PlantSpec")
    return spec.validate()
