"""The float32 back end's pipeline: spec + options -> op lists -> C fragments -> templates -> files.

    generate(spec, options, out_dir)        # writes kappa_config.h, kappa_controller.{h,c},
                                            # kappa_manifest.json into out_dir

`FloatBackend` is this pipeline as a `codegen.backends.Backend` (numeric "float"); the CLI, SIL,
PIL and the firmware build reach it through that table.

Steps (each a plain function, so each can be tested alone):

1. `emitted_functions`: the Functions that become C, all taken from `codegen.controller`:
   `derived` (tunables -> constants, emitted into the parameter setter), the `step` without its
   kappa output (ESO update + law + clamp, the per-sample work; `Controller.named_step`, so the
   controller's names of its quantities become the C's local names), and
   `kappa_reduction_factor` (eq. 22 from u and u_unc, only reported, so kept out of the step's
   cycle budget).
2. `sx_ops.from_function` walks each into an op list; the spec's own ode is walked too, so an
   operation the emitter lacks is reported against the spec even when the chosen options do not
   put the model in the step.
3. the float32 back end (`codegen.float_c`) turns each op list into C statements;
4. `build_context` computes every other string the templates need (macro names, literals,
   comments); the templates in codegen/templates only substitute and loop (StrictUndefined);
5. `codegen.manifest` describes the result as JSON for the host.

Output depends only on the spec, the options and this generator: no dates, paths or machine
details, so generation is byte-identical across runs and machines.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import ContextManager

import casadi as ca

from kappa.codegen import float_c, float_functions, manifest, quantities, sx_ops, templating
from kappa.codegen.backends import (GENERATOR_NAME, GENERATOR_VERSION, HostLibrary, Rendering, content_hash,
                                    write_files)
from kappa.codegen.c_format import c_comment, c_float, c_float_toward_zero, c_macro, c_string
from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.errors import SpecError
from kappa.codegen.protocol import ARMED
from kappa.codegen.spec import PlantSpec

__all__ = ["FloatBackend", "GENERATOR_NAME", "GENERATOR_VERSION", "build_context", "content_hash", "differences",
           "emitted_functions", "generate", "render", "write_files"]

NUMERIC = "float"

#: step outputs computed per sample (kappa is computed by kappa_reduction_factor)
STEP_OUTPUTS = ("u", "state_next", "u_unc", "estimate")
#: the step's C inputs: casadi input name -> C expression for element e (format field {e})
STEP_INPUT_C = {
    "state": "s->xh[{e}]", "y": "in->y", "gyro": "in->gyro", "r": "in->r", "rd": "in->rd",
    "rdd": "in->rdd",
}
STEP_OUTPUT_C = {"u": "u", "state_next": "xn[{e}]", "u_unc": "out->u_unc", "estimate": "out->xh[{e}]"}
#: C names kappa_step already uses (its parameters and locals): no named quantity may take them
STEP_RESERVED = ("s", "d", "in", "out", "u", "xn")
#: the same for kappa_reduction_factor (both back ends': the fixed one declares kappa_w too)
KAPPA_RESERVED = ("u", "u_unc", "d", "kappa", "kappa_w")


def step_comments(spec: PlantSpec) -> dict[str, str]:
    """The comment before each step output's first assignment (units from codegen.quantities)."""
    third = quantities.STATE[2].with_unit(spec)
    return {
        "u": "eq. 10-11 and 21: u = clamp(kappa_w u_unc, u_lo, u_hi)",
        "state_next": f"ESO update for the next sample (eq. 41, discretised), torque u held over Ts; xh[2] = {third}",
        "u_unc": "eq. 12: unconstrained torque",
        "estimate": f"ESO estimate the law used at this sample (eq. 41-45); xh[2] = {third}",
    }


@dataclass(frozen=True)
class EmittedFunctions:
    """The three Functions that become C, and the controller they come from."""

    controller: Controller
    derived: ca.Function
    step: ca.Function  # controller.named_step restricted to STEP_OUTPUTS (codegen.sx_ops.without_names: plain)
    kappa: ca.Function  # (u, u_unc, derived) -> kappa of eq. 22


def emitted_functions(spec: PlantSpec, options: ControllerOptions | None = None) -> EmittedFunctions:
    controller = Controller(spec, options)
    return EmittedFunctions(controller, controller.derived, controller.named_step(STEP_OUTPUTS),
                            controller.reduction_factor_function)


def check_spec_ops(spec: PlantSpec) -> None:
    """Raise UnsupportedOpError if the spec's ode uses an operation the emitter lacks."""
    symbols = [spec.position, spec.velocity, spec.torque, spec.physical_symbols]
    fn = ca.Function(f"{spec.name}_ode", symbols, [spec.acceleration], ["position", "velocity", "torque", "physical"],
                     ["x2_dot"], {"live_variables": False})
    sx_ops.from_function(fn, context=f"{spec.label}: ode[1] (x2')")


# --------------------------------------------------------------------------- C fragments
def _inputs_map(ops: sx_ops.OpList, table: dict[str, str], derived_names: list[str]) -> dict:
    mapping = {}
    for i, port in enumerate(ops.inputs):
        for e in range(port.size):
            if port.name == "derived":
                mapping[(i, e)] = f"d->{derived_names[e]}"
            elif port.name == "tunables":
                mapping[(i, e)] = table[e]
            else:
                mapping[(i, e)] = table[port.name].format(e=e)
    return mapping


def _outputs_map(ops: sx_ops.OpList, table: dict[str, str]) -> dict:
    return {(o, e): table[port.name].format(e=e) for o, port in enumerate(ops.outputs) for e in range(port.size)}


def used_inputs(ops: sx_ops.OpList) -> list[str]:
    """Names of the inputs the op list reads, in input order."""
    used = {op.port[0] for op in ops.simplify().ops if op.kind == "input"}
    return [p.name for i, p in enumerate(ops.inputs) if i in used]


def build_context(spec: PlantSpec, options: ControllerOptions, fns: EmittedFunctions) -> dict:
    """Every value the kappa_*.j2 templates substitute."""
    controller = fns.controller
    derived_names = controller.derived_names
    for needed in ("law_kappa_w", "u_lo", "u_hi"):  # the template's clamp guard and eq. 22 use them
        if needed not in derived_names:
            raise SpecError(f"spec {spec.name!r}: the controller has no derived constant {needed!r}")
    param_macros = [f"KAPPA_PARAM_{c_macro(t.name)}" for t in spec.tunables]

    derived_ops = sx_ops.from_function(fns.derived, f"spec {spec.name!r}: derived")
    derived_in = [f"p->values[{m}]" for m in param_macros]
    derived_code = float_c.emit(
        derived_ops, _inputs_map(derived_ops, derived_in, derived_names),
        {(0, e): f"d->{n}" for e, n in enumerate(derived_names)},
        comments={0: "derived constants (recomputed here, never in kappa_step)"},
    )
    step_ops = sx_ops.from_function(fns.step, f"spec {spec.name!r}: step")
    derived_port = step_ops.input_index("derived")
    defaults = controller.derived_values()
    unit_inputs = {(derived_port, e) for e, v in enumerate(defaults) if float(v) == 1.0}
    step_code = float_c.emit(
        step_ops, _inputs_map(step_ops, STEP_INPUT_C, derived_names), _outputs_map(step_ops, STEP_OUTPUT_C),
        comments={o: c_comment(step_comments(spec)[p.name]) for o, p in enumerate(step_ops.outputs)}, reserved=STEP_RESERVED,
        unit_inputs=unit_inputs, clamp_guard="u_unc", exact_sums=True,
    )
    kappa_ops = sx_ops.from_function(fns.kappa, f"spec {spec.name!r}: kappa")
    kappa_code = float_c.emit(
        kappa_ops, _inputs_map(kappa_ops, {"u": "u", "u_unc": "u_unc"}, derived_names),
        {(0, 0): "kappa"}, comments={0: "eq. 22: kappa = u / u_unc, kappa_w where u_unc = 0"},
        reserved=KAPPA_RESERVED,
    )
    # a non-finite input makes u_unc non-finite, which the step's one check catches; inputs
    # the law does not read (none for the built-in options) are checked on their own
    cone = step_ops.simplify().inputs_reaching("u_unc")
    in_law = {step_ops.inputs[i].name for i, _ in cone}
    guard_inputs = [STEP_INPUT_C[n] for n in used_inputs(step_ops)
                    if n not in ("state", "derived") and n not in in_law]
    # a clamp (the ESO innovation's) turns an infinite estimate into a finite bound: the value
    # entering it is checked itself, where it is computed (float_c.emit's clamp_guard)
    guard_flags = list(step_code.finite_flags)
    # the next ESO state is stored only while finite: an update can overflow (a state far outside
    # its declared range) even where u_unc did not
    guard_state = [STEP_OUTPUT_C["state_next"].format(e=e) for e in range(3)]
    libm = sorted(derived_code.libm | step_code.libm | kappa_code.libm)

    params = []
    for t, macro in zip(spec.tunables, param_macros):
        base = f"KAPPA_{c_macro(t.name)}"
        if t.kind == "int" and max(abs(t.min), abs(t.max)) > 2**31 - 1:
            raise SpecError(f"spec {spec.name!r}: int tunable {t.name} does not fit 32 bits")
        params.append({
            "name": t.name, "id_macro": macro, "table_name": c_macro(t.name), "min_macro": f"{base}_MIN", "max_macro": f"{base}_MAX",
            "default_macro": f"{base}_DEFAULT", "min": c_float(t.min, f"{t.name} min"),
            "max": c_float(t.max, f"{t.name} max"),
            "default": c_float(t.default, f"{t.name} default"),
            "unit": c_comment(t.unit) or "-", "kind": t.kind, "is_int": t.kind == "int", "doc": c_comment(t.doc),
            "armed": t.armed, "armed_macro": f"{base}_ARMED", "armed_code": ARMED.value(t.armed),
        })
    ranges = [{"macro": f"KAPPA_RANGE_{c_macro(name)}", "min": c_float(r.min), "max": c_float(r.max),
               "unit": c_comment(r.unit), "doc": c_comment(r.doc or name)} for name, r in sorted(spec.ranges.items())]
    derived = [{"name": n, "doc": c_comment(quantities.derived(n).doc), "unit": c_comment(quantities.derived(n).unit(spec))}
               for n in derived_names]
    c_types = {"uint32": "uint32_t", "uint16": "uint16_t", "float32": "float", "int16": "int16_t",
               "int32": "int32_t", "uint8": "uint8_t", "int8": "int8_t"}
    telemetry = [{"name": f["name"], "c_type": c_types[f["type"]], "unit": c_comment(f["unit"]) or "-",
                  "doc": c_comment(f["doc"])} for f in manifest.telemetry_fields(spec)]
    lo, hi = spec.input_bounds
    return {
        "telemetry": telemetry,
        "telemetry_hash": f"0x{manifest.telemetry_hash(manifest.telemetry_fields(spec)):04X}u",
        "generator": GENERATOR_NAME,
        "generator_version": GENERATOR_VERSION,
        "generator_version_code": f"0x{manifest.version_code(GENERATOR_VERSION):04X}u",
        "spec_name": spec.name,
        "spec_name_c": c_string(spec.name),
        "spec_doc": c_comment(spec.doc),
        "spec_hash": spec.hash,
        "spec_hash32": f"0x{spec.hash32:08X}UL",
        "numeric": NUMERIC,
        "options": options,
        "options_label": options.label,
        "discretisation_c": c_string(options.discretisation),
        "model_assisted": int(options.model_assisted),
        "velocity_gyro": int(options.velocity_source == "gyro"),
        "innovation_limit_c": c_float(options.innovation_limit or 0.0, "innovation_limit"),
        "innovation_limit_doc": "none" if options.innovation_limit is None else f"{options.innovation_limit:g} rad",
        "b_nominal": c_float(spec.b_nominal, "b"),
        "units": {role: c_comment(unit) for role, unit in spec.units.items()},
        **quantities.float_api_context(spec),
        "u_min": c_float_toward_zero(lo, "U_min"),
        "u_max": c_float_toward_zero(hi, "U_max"),
        "params": params,
        "param_count": len(params),
        "ranges": ranges,
        "derived": derived,
        "derived_count": len(derived),
        "derive_lines": derived_code.lines,
        "step_lines": step_code.lines,
        "kappa_lines": kappa_code.lines,
        "guard_inputs": guard_inputs,
        "guard_flags": guard_flags,
        "exact_sums": step_code.exact_sums,
        "guard_state": guard_state,
        "libm": libm,
        "needs_math_h": bool(libm),
        **float_functions.template_context(derived_code.helpers | step_code.helpers | kappa_code.helpers),
    }


# --------------------------------------------------------------------------- rendering
C_TEMPLATES = {
    "kappa_config.h": "kappa_config.h.j2",
    "kappa_controller.h": "kappa_controller.h.j2",
    "kappa_controller.c": "kappa_controller.c.j2",
}
MANIFEST = "kappa_manifest.json"
FILES = (*C_TEMPLATES, MANIFEST)
#: the host shim of the SIL library (batches and a timing loop in C)
HOST_SHIM = "bench_host.c"


def render(spec: PlantSpec, options: ControllerOptions | None = None) -> dict[str, str]:
    """File name -> content of every generated file (nothing written)."""
    spec = spec.validate()
    options = (options or ControllerOptions()).validate()
    check_spec_ops(spec)
    fns = emitted_functions(spec, options)
    context = build_context(spec, options, fns)
    env = templating.environment()
    files = {name: env.get_template(template).render(**context) for name, template in C_TEMPLATES.items()}
    doc = manifest.build_manifest(spec, options, fns.controller, numeric=NUMERIC,
                                  generator=GENERATOR_NAME, generator_version=GENERATOR_VERSION,
                                  files=files)
    files[MANIFEST] = manifest.dumps(doc)
    return files


def generate(spec: PlantSpec, options: ControllerOptions | None = None,
             out_dir: Path | str | None = None) -> dict[str, Path]:
    """Render and write the float back end's files into `out_dir` (default firmware/generated/).

    Files whose content is unchanged are not rewritten. Returns file name -> path.
    """
    from kappa.codegen import backends

    return backends.generate(spec, options, out_dir, NUMERIC).paths


def differences(spec: PlantSpec, out_dir: Path | str, options: ControllerOptions | None = None) -> list[str]:
    """Names of the float back end's files that are missing from or differ in `out_dir`."""
    from kappa.codegen import backends

    return backends.differences(backends.render(spec, options, NUMERIC), out_dir)


class FloatBackend:
    """The float32 back end as a `codegen.backends.Backend`."""

    numeric = NUMERIC
    description = "float32 C (kappa_controller.{h,c}, kappa_config.h, kappa_manifest.json)"
    run_label = ""
    code_label = "C"
    firmware_file_names = FILES

    def render(self, spec: PlantSpec, options: ControllerOptions) -> Rendering:
        files = render(spec, options)
        return Rendering(NUMERIC, files, {"files": sorted(files)})

    def firmware_files(self, spec: PlantSpec, options: ControllerOptions) -> dict[str, str]:
        return render(spec, options)

    def summary(self, spec: PlantSpec, options: ControllerOptions) -> tuple[str, ...]:
        return ()

    def progress(self) -> ContextManager:
        return contextlib.nullcontext()   # a render takes well under a second

    def host_library(self, spec: PlantSpec, options: ControllerOptions) -> HostLibrary:
        from kappa.codegen import paths

        files = dict(render(spec, options))
        files[HOST_SHIM] = (paths.FIRMWARE_DIR / "bench" / HOST_SHIM).read_text()
        return HostLibrary(files, ("kappa_controller.c", HOST_SHIM), "libkappa_sil.so", "sil", spec.name)
