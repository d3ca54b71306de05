"""Software in the loop: the generated C controller, built for the host, as a SampledController.

`SilController` has the constructor and interface of `sim.kappa_controller.KappaController`,
so any scenario can run it in place of the Python reference. Behind it is the very C that goes
on the UNO (`codegen.generate.render` for the spec and options) with the host shim
firmware/bench/bench_host.c, compiled by `codegen.host_library.shared_library` into
build/sil/<spec>-<content hash>/libkappa_sil.so and loaded with ctypes.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from kappa.codegen import paths
from kappa.codegen import generate as gen
from kappa.host.c_step import GeneratedStep
from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.errors import ParameterError
from kappa.codegen.host_library import shared_library
from kappa.codegen.spec import PlantSpec

DEFAULT_BUILD_DIR = paths.build_dir("sil")
HOST_SHIM = paths.FIRMWARE_DIR / "bench" / "bench_host.c"
LIB_NAME = "libkappa_sil.so"
#: columns of kappa_sil_batch / kappa_sil_sequence outputs
OUTPUT_COLUMNS = ("u", "u_unc", "kappa", "xh1", "xh2", "xh3", "next1", "next2", "next3")
STATUS_TEXT = {1: "unknown parameter", 2: "out of range", 3: "not finite"}


def build_library(spec: PlantSpec, options: ControllerOptions | None = None, numeric: str = "float",
                  build_dir: Path | str | None = None) -> Path:
    """Generate, compile (unless cached) and return the path of the SIL shared library."""
    files = dict(gen.render(spec, options, numeric))
    files["bench_host.c"] = HOST_SHIM.read_text()
    root = Path(build_dir) if build_dir is not None else DEFAULT_BUILD_DIR
    return shared_library(files, ["kappa_controller.c", "bench_host.c"], root, spec.name, LIB_NAME)


@dataclass
class SilLibrary:
    """The loaded shared library with its ctypes signatures and sizes."""

    path: Path
    lib: ctypes.CDLL
    param_count: int
    derived_count: int

    @classmethod
    def load(cls, path: Path) -> "SilLibrary":
        lib = _load(str(path))
        f, p, i32 = ctypes.c_float, ctypes.c_void_p, ctypes.c_int
        lib.kappa_params_init.argtypes = [p, p]
        lib.kappa_params_init.restype = None
        lib.kappa_param_set.argtypes = [p, p, ctypes.c_uint8, f]
        lib.kappa_param_set.restype = i32
        lib.kappa_state_init.argtypes = [p, f]
        lib.kappa_state_init.restype = None
        lib.kappa_step.argtypes = [p, p, p, p]
        lib.kappa_step.restype = f
        lib.kappa_reduction_factor.argtypes = [f, f, p]
        lib.kappa_reduction_factor.restype = f
        lib.kappa_sil_batch.argtypes = [i32, p, p, p, p]
        lib.kappa_sil_batch.restype = None
        lib.kappa_sil_sequence.argtypes = [i32, f, p, p, p]
        lib.kappa_sil_sequence.restype = None
        lib.kappa_sil_time_ns.argtypes = [ctypes.c_long, i32, p, p]
        lib.kappa_sil_time_ns.restype = ctypes.c_double
        lib.kappa_sil_spec_hash.restype = ctypes.c_uint32
        return cls(path, lib, lib.kappa_sil_param_count(), lib.kappa_sil_derived_count())


@lru_cache(maxsize=None)
def _load(path: str) -> ctypes.CDLL:
    return ctypes.CDLL(path)


def _floats(n: int):
    return (ctypes.c_float * n)()


class SilController(GeneratedStep):
    """The generated C controller as a SampledController (see module docstring).

    Parameters
    ----------
    spec, tunables, options, label : as for `sim.kappa_controller.KappaController`; tunables are
        applied through `kappa_param_set`, so the C's own range checks are the ones in force.
    numeric : the generator back end ("float").
    build_dir : where libraries are cached (default build/sil/).
    """

    def __init__(self, spec: PlantSpec, tunables: dict[str, float] | None = None,
                 options: ControllerOptions | None = None, label: str = "kappa-sil",
                 numeric: str = "float", build_dir: Path | str | None = None) -> None:
        self.spec = spec.validate()
        self.options = (options or ControllerOptions()).validate()
        self.numeric = numeric
        self.label = label
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        self.library = SilLibrary.load(build_library(self.spec, self.options, numeric, build_dir))
        self._lib = self.library.lib
        self.params = _floats(self.library.param_count)
        self.derived = _floats(self.library.derived_count)
        self._declared: dict[int, float] = {}
        self._lib.kappa_params_init(self.params, self.derived)
        for i, t in enumerate(self.spec.tunables):
            self.set_parameter(t.name, self.tunables[t.name], _index=i)
        self.state = _floats(3)
        self._input = _floats(5)
        self._output = _floats(5)
        self._lib.kappa_state_init(self.state, 0.0)

    def set_parameter(self, name: str, value: float, _index: int | None = None) -> None:
        """kappa_param_set by name; raises ParameterError with the C's reason when refused."""
        index = _index if _index is not None else [t.name for t in self.spec.tunables].index(name)
        status = self._lib.kappa_param_set(self.params, self.derived, index, float(value))
        if status != 0:
            raise ParameterError(f"{name}: {value!r} refused by the generated C ({STATUS_TEXT.get(status, status)})")
        self.tunables[name] = float(np.float32(value))
        self._declared = {}

    def derived_values(self) -> np.ndarray:
        return np.array(self.derived[:], dtype=np.float64)

    def declared_torque_bounds(self) -> tuple[float, float]:
        """[u_lo, u_hi] of eq. 21 as kappa_param_set derived them (float32) [N m]."""
        lo, hi = self._bound_slots()
        return self._declared.get(lo, self.derived[lo]), self._declared.get(hi, self.derived[hi])

    def set_torque_bounds(self, lo: float, hi: float) -> None:
        """The bounds of eq. 21 for the next steps, as the firmware passes the motor's achievable
        range to kappa_step (sim.motor_drive); a later set_parameter restores the declared ones."""
        i_lo, i_hi = self._bound_slots()
        self._declared.setdefault(i_lo, self.derived[i_lo])
        self._declared.setdefault(i_hi, self.derived[i_hi])
        self.derived[i_lo], self.derived[i_hi] = lo, hi

    def _bound_slots(self) -> tuple[int, int]:
        if getattr(self, "_slots", None) is None:
            names = Controller(self.spec, self.options).derived_names
            self._slots = names.index("u_lo"), names.index("u_hi")
        return self._slots

    # ----------------------------------------------------------------- batch helpers (tests, bench)
    def batch(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Independent steps: states (N, 3), inputs (N, 5) -> (N, 9), columns OUTPUT_COLUMNS."""
        states = np.ascontiguousarray(states, dtype=np.float32)
        inputs = np.ascontiguousarray(inputs, dtype=np.float32)
        n = len(states)
        out = np.zeros((n, len(OUTPUT_COLUMNS)), dtype=np.float32)
        self._lib.kappa_sil_batch(n, states.ctypes.data, inputs.ctypes.data, self.derived, out.ctypes.data)
        return out

    def sequence(self, inputs: np.ndarray, y0: float = 0.0) -> np.ndarray:
        """Steps in sequence from kappa_state_init(y0): inputs (N, 5) -> (N, 9)."""
        inputs = np.ascontiguousarray(inputs, dtype=np.float32)
        out = np.zeros((len(inputs), len(OUTPUT_COLUMNS)), dtype=np.float32)
        self._lib.kappa_sil_sequence(len(inputs), y0, inputs.ctypes.data, self.derived, out.ctypes.data)
        return out

    def time_step_ns(self, inputs: np.ndarray, steps: int = 200_000) -> float:
        """Mean ns per kappa_step, timed by a loop inside the library (no ctypes overhead)."""
        inputs = np.ascontiguousarray(inputs, dtype=np.float32)
        return float(self._lib.kappa_sil_time_ns(steps, len(inputs), inputs.ctypes.data, self.derived))
