"""The generated fixed-point C on the host: a ctypes library, a SampledController, batches.

`FixedSilController` has the constructor of `sim.kappa_controller.KappaController` (and of
`host.sil.SilController`), so `sim.scenarios.run_scenario(name, kappa_backend=fixed_backend)`
runs any scenario with the fixed-point C in the loop. Behind it is `kappa_controller_fixed.c`
as `render_fixed` writes it, plus a small host shim (template fixed_host.j2), compiled by
`codegen.host_library.shared_library` into build/sil_fixed/<spec>-<content hash>/libkappa_fixed.so. The controller calls
the float API (`kappa_step`), as the firmware's control loop does; `FixedLibrary.batch` calls
`kappa_step_q` on integer inputs, for the bit-exact comparison with codegen.fixed.int_model.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from kappa.codegen import paths
from kappa.codegen import generate as gen
from kappa.host.c_step import GeneratedStep
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.errors import ParameterError
from kappa.codegen.host_library import shared_library
from kappa.codegen.fixed.backend import FixedBuild, cached_build
from kappa.codegen.fixed.design import FixedOptions
from kappa.codegen.spec import PlantSpec

DEFAULT_BUILD_DIR = paths.build_dir("sil_fixed")
LIB_NAME = "libkappa_fixed.so"
OUT_COLUMNS = ("u", "u_unc", "xh1", "xh2", "xh3", "x1", "x2", "x3")


def host_sources(build: FixedBuild) -> dict[str, str]:
    """The files the host library is built from (generated C, config, shim)."""
    files = {k: v for k, v in build.files.items() if k.endswith((".c", ".h"))}
    files["kappa_config.h"] = gen.render(build.design.spec, build.design.options)["kappa_config.h"]
    env = gen.template_environment()
    files["kappa_fixed_host.c"] = env.get_template("fixed_host.j2").render(
        derived=build.context["derived"], state=build.context["state"], signals=build.context["signal_names"],
        derived_count=build.context["derived_count"])
    return files


def build_library(build: FixedBuild, build_dir: Path | str | None = None) -> Path:
    """Compile (unless cached) the host library of `build`; return its path."""
    root = Path(build_dir) if build_dir is not None else DEFAULT_BUILD_DIR
    return shared_library(host_sources(build), ["kappa_controller_fixed.c", "kappa_fixed_host.c"], root,
                          build.design.spec.name, LIB_NAME)


@lru_cache(maxsize=None)
def _load(path: str) -> ctypes.CDLL:
    lib = ctypes.CDLL(path)
    p, i32, f = ctypes.c_void_p, ctypes.c_int, ctypes.c_float
    lib.kappa_params_init.argtypes = [p, p]
    lib.kappa_param_set.argtypes = [p, p, ctypes.c_uint8, f]
    lib.kappa_param_set.restype = i32
    lib.kappa_state_init.argtypes = [p, f]
    lib.kappa_step.argtypes = [p, p, p, p]
    lib.kappa_step.restype = f
    lib.kappa_reduction_factor.argtypes = [f, f, p]
    lib.kappa_reduction_factor.restype = f
    lib.kappa_fx_batch.argtypes = [i32, p, p, p, p]
    lib.kappa_fx_set_all.argtypes = [p, p, p]
    lib.kappa_fx_set_all.restype = i32
    lib.kappa_fx_derived_get.argtypes = [p, p]
    lib.kappa_fx_derived_put.argtypes = [p, p]
    lib.kappa_fx_state_get.argtypes = [p, p]
    lib.kappa_fx_sizes.argtypes = [i32]
    lib.kappa_input_to_q.argtypes = [p, p]
    lib.kappa_input_to_q.restype = ctypes.c_bool
    lib.kappa_output_from_q.argtypes = [p, p]
    lib.kappa_output_from_q.restype = f
    return lib


_CTYPES = {"int16_t": ctypes.c_int16, "int32_t": ctypes.c_int32}


class FixedLibrary:
    """The host build of one FixedBuild, with typed helpers."""

    def __init__(self, build: FixedBuild, build_dir: Path | str | None = None) -> None:
        self.build = build
        self.path = build_library(build, build_dir)
        self.lib = _load(str(self.path))
        self.n_derived = self.lib.kappa_fx_derived_count()
        self.n_params = self.lib.kappa_fx_param_count()
        self.sizes = [self.lib.kappa_fx_sizes(i) for i in range(4)]

    def new(self, which: int):
        return ctypes.create_string_buffer(self.sizes[which])

    def derived_of(self, tunables: np.ndarray) -> np.ndarray:
        """Quantised derived constants (int32 per constant) for each row of tunables (spec order)."""
        tunables = np.atleast_2d(np.asarray(tunables, dtype=np.float32))
        out = np.zeros((len(tunables), self.n_derived), dtype=np.int32)
        p, d = self.new(0), self.new(1)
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


class FixedSilController(GeneratedStep):
    """The generated fixed-point C as a SampledController (see the module docstring).

    Parameters
    ----------
    spec, tunables, options, label : as for `sim.kappa_controller.KappaController`; tunables go
        through the C's kappa_param_set (its range checks apply).
    fixed : FixedOptions of the design (default FixedOptions()).
    build_dir : where host libraries are cached (default build/sil_fixed/).
    """

    def __init__(self, spec: PlantSpec, tunables: dict[str, float] | None = None,
                 options: ControllerOptions | None = None, label: str = "kappa-fixed",
                 fixed: FixedOptions | None = None, build_dir: Path | str | None = None) -> None:
        self.spec = spec.validate()
        self.options = (options or ControllerOptions()).validate()
        self.label = label
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        self.library = FixedLibrary(cached_build(self.spec, self.options, fixed), build_dir)
        lib = self._lib = self.library.lib
        self.params, self.derived = self.library.new(0), self.library.new(1)
        lib.kappa_params_init(self.params, self.derived)
        for i, t in enumerate(self.spec.tunables):
            status = lib.kappa_param_set(self.params, self.derived, i, float(self.tunables[t.name]))
            if status != 0:
                raise ParameterError(f"{t.name}: {self.tunables[t.name]!r} refused by the generated C (status {status})")
        self.state = self.library.new(2)
        self._input = (ctypes.c_float * 5)()
        self._output = (ctypes.c_float * 5)()
        lib.kappa_state_init(self.state, 0.0)


def fixed_backend(spec, tunables, options, label):
    """The KappaBackend of sim.scenarios (kappa sil --numeric fixed)."""
    return FixedSilController(spec, tunables, options, label)
