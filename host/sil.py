"""Software in the loop: the generated C, built for the host, as a SampledController, for either
numeric.

`SilController(spec, tunables, options, label, numeric=...)` has the constructor and interface of
`sim.kappa_controller.KappaController`, so any scenario runs it in place of the Python reference
(`sil_backend(numeric)` is the `kappa_backend` of sim.scenarios). Behind it is the very C that goes
on the UNO: the back end of `numeric` (codegen.backends: "float" or "fixed", or a Backend such as
FixedBackend(FixedOptions(...))) says which files the host library is compiled from (its
generated C and its host shim); `codegen.host_library.shared_library` compiles them into
build/<sil|sil_fixed>/<spec>-<content hash>/ and ctypes loads the result.

Both back ends export the same float API, which is all a SilController calls: kappa_state_init(state,
y0), kappa_step(state, derived, in, out) with `in` = y, gyro, r, rd, rdd and `out` = u, u_unc,
xh1..xh3, kappa_reduction_factor(u, u_unc, derived) (eq. 22, outside the step),
kappa_params_init and kappa_param_set; each host shim adds kappa_sil_sizes (the structs' bytes).
The float shim (firmware/bench/bench_host.c) adds batches and a timing loop in C (`batch`,
`sequence`, `time_step_ns`); the fixed-point shim (template fixed_host.j2) adds the integer API,
which `FixedLibrary` wraps for the bit-exact comparison with codegen.fixed.int_model.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache, partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from kappa.codegen import backends, paths
from kappa.codegen.backends import Backend, HostLibrary
from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.errors import KappaError, ParameterError
from kappa.codegen.host_library import shared_library
from kappa.codegen.spec import PlantSpec
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample, kappa_extras

if TYPE_CHECKING:
    from kappa.codegen.fixed.backend import FixedBuild

__all__ = ["FixedLibrary", "OUTPUT_COLUMNS", "OUT_COLUMNS", "SilController", "SilLibrary", "build_library",
           "implementation_name", "sil_backend"]

#: columns of the float shim's kappa_sil_batch / kappa_sil_sequence outputs
OUTPUT_COLUMNS = ("u", "u_unc", "kappa", "xh1", "xh2", "xh3", "next1", "next2", "next3")
#: columns of the fixed-point shim's integer batch (kappa_fx_batch)
OUT_COLUMNS = ("u", "u_unc", "xh1", "xh2", "xh3", "x1", "x2", "x3")
STATUS_TEXT = {1: "unknown parameter", 2: "out of range", 3: "not finite"}
#: kappa_sil_sizes(which): kappa_params_t, kappa_derived_t, kappa_state_t, kappa_output_t
PARAMS, DERIVED, STATE, OUTPUT = range(4)


def compile_library(host: HostLibrary, build_dir: Path | str | None = None) -> Path:
    """Compile (unless cached) a back end's host library; its path. build_dir: the root under
    which the library's directory goes (default build/<host.build_subdir>)."""
    root = Path(build_dir) if build_dir is not None else paths.build_dir(host.build_subdir)
    return shared_library(dict(host.files), list(host.sources), root, host.prefix, host.lib_name)


def build_library(spec: PlantSpec, options: ControllerOptions | None = None, numeric: str | Backend = "float",
                  build_dir: Path | str | None = None) -> Path:
    """Generate with the back end of `numeric`, compile (unless cached) and return the path of
    the SIL shared library."""
    options = (options or ControllerOptions()).validate()
    return compile_library(backends.get(numeric).host_library(spec.validate(), options), build_dir)


@lru_cache(maxsize=None)
def _load(path: str) -> ctypes.CDLL:
    lib = ctypes.CDLL(path)
    f, p, i32 = ctypes.c_float, ctypes.c_void_p, ctypes.c_int
    signatures = {
        "kappa_params_init": ([p, p], None), "kappa_param_set": ([p, p, ctypes.c_uint8, f], i32),
        "kappa_state_init": ([p, f], None), "kappa_step": ([p, p, p, p], f),
        "kappa_reduction_factor": ([f, f, p], f), "kappa_sil_sizes": ([i32], i32),
        # the float shim's extras
        "kappa_sil_batch": ([i32, p, p, p, p], None), "kappa_sil_sequence": ([i32, f, p, p, p], None),
        "kappa_sil_time_ns": ([ctypes.c_long, i32, p, p], ctypes.c_double),
        "kappa_sil_spec_hash": ([], ctypes.c_uint32),
        # the fixed-point shim's extras
        "kappa_fx_batch": ([i32, p, p, p, p], None), "kappa_fx_set_all": ([p, p, p], i32),
        "kappa_fx_derived_get": ([p, p], None), "kappa_fx_derived_put": ([p, p], None),
        "kappa_fx_state_get": ([p, p], None), "kappa_input_to_q": ([p, p], ctypes.c_bool),
        "kappa_output_from_q": ([p, p], f),
    }
    for name, (args, result) in signatures.items():
        if hasattr(lib, name):
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, result
    return lib


@dataclass
class SilLibrary:
    """A loaded host library of either back end: its ctypes handle and its structs' sizes."""

    path: Path
    lib: ctypes.CDLL
    sizes: tuple[int, int, int, int]  # bytes of kappa_params_t, kappa_derived_t, kappa_state_t, kappa_output_t

    @classmethod
    def load(cls, path: Path) -> "SilLibrary":
        lib = _load(str(path))
        return cls(Path(path), lib, tuple(lib.kappa_sil_sizes(i) for i in range(4)))

    def new(self, which: int):
        """A zeroed buffer the size of struct `which` (PARAMS, DERIVED, STATE or OUTPUT)."""
        return ctypes.create_string_buffer(self.sizes[which])

    def entry(self, name: str):
        """The exported function `name`; KappaError naming the library if its shim has none."""
        if not hasattr(self.lib, name):
            raise KappaError(f"{self.path.name} has no {name} (its back end's host shim does not export it)")
        return getattr(self.lib, name)


class SilController:
    """The generated C controller as a SampledController (see the module docstring).

    Parameters
    ----------
    spec, tunables, options, label : as for `sim.kappa_controller.KappaController`; tunables are
        applied through `kappa_param_set`, so the C's own range checks are the ones in force.
    numeric : the back end, "float" (default) or "fixed", or a codegen.backends.Backend.
    build_dir : where libraries are cached (default build/sil/ or build/sil_fixed/).
    """

    def __init__(self, spec: PlantSpec, tunables: dict[str, float] | None = None,
                 options: ControllerOptions | None = None, label: str = "kappa-sil",
                 numeric: str | Backend = "float", build_dir: Path | str | None = None) -> None:
        self.spec = spec.validate()
        self.options = (options or ControllerOptions()).validate()
        self.backend = backends.get(numeric)
        self.numeric = self.backend.numeric
        self.label = label
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        self.library = SilLibrary.load(build_library(self.spec, self.options, self.backend, build_dir))
        self._lib = self.library.lib
        # kappa_params_t is float values[KAPPA_PARAM_COUNT] in both back ends
        self.params = (ctypes.c_float * (self.library.sizes[PARAMS] // ctypes.sizeof(ctypes.c_float)))()
        self.derived = self.library.new(DERIVED)
        self._declared: tuple[float, float] | None = None
        self._lib.kappa_params_init(self.params, self.derived)
        for i, t in enumerate(self.spec.tunables):
            self.set_parameter(t.name, self.tunables[t.name], _index=i)
        self.state = self.library.new(STATE)
        self._input = (ctypes.c_float * 5)()
        self._output = (ctypes.c_float * 5)()
        self._lib.kappa_state_init(self.state, 0.0)

    # ----------------------------------------------------------------- SampledController
    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        self._lib.kappa_state_init(self.state, measurement.position)

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        gyro = measurement.gyro if measurement.gyro is not None else 0.0
        i = self._input
        i[0], i[1], i[2], i[3], i[4] = measurement.position, gyro, reference.r, reference.rd, reference.rdd
        out = self._output
        u = self._lib.kappa_step(self.state, self.derived, i, out)
        kappa = self._lib.kappa_reduction_factor(out[0], out[1], self.derived)
        return ControlOutput(torque=float(u), kappa=float(kappa),
                             extras=kappa_extras(out[1], out[2:5], self.spec.b_nominal))

    def set_parameter(self, name: str, value: float, _index: int | None = None) -> None:
        """kappa_param_set by name; raises ParameterError with the C's reason when refused."""
        index = _index if _index is not None else [t.name for t in self.spec.tunables].index(name)
        status = self._lib.kappa_param_set(self.params, self.derived, index, float(value))
        if status != 0:
            raise ParameterError(f"{name}: {value!r} refused by the generated C ({STATUS_TEXT.get(status, status)})")
        self.tunables[name] = float(np.float32(value))
        self._declared = None

    # ----------------------------------------------------------------- the float shim's helpers
    def derived_values(self) -> np.ndarray:
        """The derived constants as the C holds them (the float back end's: float32 each)."""
        count = self.library.entry("kappa_sil_derived_count")()
        return np.frombuffer(self.derived.raw, dtype=np.float32, count=count).astype(np.float64)

    # ----------------------------------------------------------------- the motor stage (sim.motor_drive)
    @property
    def takes_torque_bounds(self) -> bool:
        """The float back end's derived constants hold u_lo, u_hi as float32 (the firmware passes
        the motor's bounds to kappa_step so); the fixed-point one's are Q constants: sim.motor_drive
        clamps after its step, as the fixed-point firmware does."""
        return self.numeric == "float"

    def declared_torque_bounds(self) -> tuple[float, float]:
        """[u_lo, u_hi] of eq. 21 [N m]: as kappa_param_set derived them (float), or
        max(U_min, -limit), min(U_max, limit) in float32 (fixed point, as the firmware's runtime)."""
        if self._declared is None:
            if self.takes_torque_bounds:
                view, (i_lo, i_hi) = self._derived_floats(), self._bound_slots()
                self._declared = float(view[i_lo]), float(view[i_hi])
            else:
                lo, hi = (float(np.float32(b)) for b in self.spec.input_bounds)
                limit = float(np.float32(self.tunables["torque_limit"]))
                self._declared = max(lo, -limit), min(hi, limit)
        return self._declared

    def set_torque_bounds(self, lo: float, hi: float) -> None:
        """The bounds of eq. 21 for the next steps (float back end), as the firmware passes the
        motor's achievable range to kappa_step; a later set_parameter restores the declared ones."""
        if not self.takes_torque_bounds:
            raise KappaError("the fixed-point controller's torque bounds are Q constants: clamp after its step")
        self.declared_torque_bounds()
        view, (i_lo, i_hi) = self._derived_floats(), self._bound_slots()
        view[i_lo], view[i_hi] = lo, hi

    def _derived_floats(self):
        count = self.library.entry("kappa_sil_derived_count")()
        return (ctypes.c_float * count).from_buffer(self.derived)

    def _bound_slots(self) -> tuple[int, int]:
        if getattr(self, "_slots", None) is None:
            names = Controller(self.spec, self.options).derived_names
            self._slots = names.index("u_lo"), names.index("u_hi")
        return self._slots

    def batch(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Independent steps: states (N, 3), inputs (N, 5) -> (N, 9), columns OUTPUT_COLUMNS."""
        states = np.ascontiguousarray(states, dtype=np.float32)
        inputs = np.ascontiguousarray(inputs, dtype=np.float32)
        n = len(states)
        out = np.zeros((n, len(OUTPUT_COLUMNS)), dtype=np.float32)
        self.library.entry("kappa_sil_batch")(n, states.ctypes.data, inputs.ctypes.data, self.derived,
                                              out.ctypes.data)
        return out

    def sequence(self, inputs: np.ndarray, y0: float = 0.0) -> np.ndarray:
        """Steps in sequence from kappa_state_init(y0): inputs (N, 5) -> (N, 9)."""
        inputs = np.ascontiguousarray(inputs, dtype=np.float32)
        out = np.zeros((len(inputs), len(OUTPUT_COLUMNS)), dtype=np.float32)
        self.library.entry("kappa_sil_sequence")(len(inputs), y0, inputs.ctypes.data, self.derived, out.ctypes.data)
        return out

    def time_step_ns(self, inputs: np.ndarray, steps: int = 200_000) -> float:
        """Mean ns per kappa_step, timed by a loop inside the library (no ctypes overhead)."""
        inputs = np.ascontiguousarray(inputs, dtype=np.float32)
        return float(self.library.entry("kappa_sil_time_ns")(steps, len(inputs), inputs.ctypes.data, self.derived))


def sil_backend(numeric: str | Backend = "float"):
    """The KappaBackend of sim.scenarios (spec, tunables, options, label) -> SilController."""
    return partial(SilController, numeric=numeric)


def implementation_name(numeric: str | Backend = "float") -> str:
    """What an experiment calls the generated C of a back end (its `implementation`): "float_c",
    "fixed_c" (sim.experiment_schema). A name is not looked up (the fixed back end stays unimported)."""
    name = numeric if isinstance(numeric, str) else numeric.numeric
    if name not in backends.NUMERICS:
        raise KappaError(f"numeric back end {name!r} is not available; choose from {', '.join(backends.NUMERICS)}")
    return f"{name}_c"


# --------------------------------------------------------------------------- the integer API
_CTYPES = {"int16_t": ctypes.c_int16, "int32_t": ctypes.c_int32}


class FixedLibrary:
    """The host build of one FixedBuild with the fixed-point shim's integer entry points typed:
    kappa_step_q on N cases (`batch`), the quantised derived constants of tunables, and the float
    API's input and output conversions."""

    def __init__(self, build: "FixedBuild", build_dir: Path | str | None = None) -> None:
        from kappa.codegen.fixed.backend import host_library as fixed_host_library

        self.build = build
        self.library = SilLibrary.load(compile_library(fixed_host_library(build), build_dir))
        self.path = self.library.path
        self.lib = self.library.lib
        self.n_derived = self.lib.kappa_fx_derived_count()
        self.n_params = self.lib.kappa_fx_param_count()
        self.sizes = list(self.library.sizes)

    def new(self, which: int):
        return self.library.new(which)

    def derived_of(self, tunables: np.ndarray) -> np.ndarray:
        """Quantised derived constants (int32 per constant) for each row of tunables (spec order)."""
        tunables = np.atleast_2d(np.asarray(tunables, dtype=np.float32))
        out = np.zeros((len(tunables), self.n_derived), dtype=np.int32)
        p, d = self.new(PARAMS), self.new(DERIVED)
        for k, row in enumerate(tunables):
            row = np.ascontiguousarray(row)
            status = self.lib.kappa_fx_set_all(p, d, row.ctypes.data)
            if status != 0:
                raise ParameterError(f"tunables {row.tolist()} refused by the generated C (status {status})")
            self.lib.kappa_fx_derived_get(d, out[k].ctypes.data)
        return out

    def inputs_to_q(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """kappa_input_to_q (the float API's input conversion) on each row of `values` (N, 5)
        float32 in the order y, gyro, r, rd, rdd: (accepted (N,) bool, Q integers (N, 5))."""
        values = np.ascontiguousarray(values, dtype=np.float32)
        q = np.zeros(values.shape, dtype=np.int16)  # kappa_input_q_t: five int16, no padding
        ok = np.array([self.lib.kappa_input_to_q(values[k].ctypes.data, q[k].ctypes.data)
                       for k in range(len(values))], dtype=bool)
        return ok, q

    def outputs_from_q(self, q: np.ndarray) -> np.ndarray:
        """kappa_output_from_q on each row of `q` (N, 5): u, u_unc, xh1, xh2, xh3 as the Q
        integers of kappa_output_q_t; returns the floats (N, 5) of kappa_output_t."""
        struct = type("kappa_output_q_t", (ctypes.Structure,),
                      {"_fields_": [(o["field"], _CTYPES[o["ctype"]]) for o in self.build.context["outputs_q"]]})
        out = np.zeros((len(q), 5), dtype=np.float32)
        for k, row in enumerate(np.asarray(q)):
            self.lib.kappa_output_from_q(ctypes.byref(struct(*(int(v) for v in row))), out[k].ctypes.data)
        return out

    def batch(self, states: np.ndarray, inputs: np.ndarray, derived: np.ndarray) -> np.ndarray:
        """kappa_step_q on N independent cases: states (N,3), inputs (N,5), derived (N,D) ints."""
        states = np.ascontiguousarray(states, dtype=np.int32)
        inputs = np.ascontiguousarray(inputs, dtype=np.int32)
        derived = np.ascontiguousarray(np.broadcast_to(derived, (len(states), self.n_derived)), dtype=np.int32)
        out = np.zeros((len(states), len(OUT_COLUMNS)), dtype=np.int32)
        self.lib.kappa_fx_batch(len(states), states.ctypes.data, inputs.ctypes.data, derived.ctypes.data,
                                out.ctypes.data)
        return out
