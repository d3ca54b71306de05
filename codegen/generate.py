"""The generation pipeline: spec + options -> op lists -> C fragments -> templates -> files.

    generate(spec, options, out_dir)        # writes kappa_config.h, kappa_controller.{h,c},
                                            # kappa_manifest.json into out_dir

Steps (each a plain function, so each can be tested alone):

1. `emitted_functions`: the Functions that become C, all taken from `codegen.controller`:
   `derived` (tunables -> constants, emitted into the parameter setter), the `step` without its
   kappa output (ESO update + law + clamp, the per-sample work), and `kappa_reduction_factor`
   (eq. 22 from u and u_unc, only reported, so kept out of the step's cycle budget).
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

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import casadi as ca
import jinja2

from kappa.codegen import paths
from kappa.codegen import control_law, float_c, float_functions, manifest, sx_ops, templating
from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.errors import KappaError, SpecError
from kappa.codegen.protocol import ARMED
from kappa.codegen.spec import PlantSpec

GENERATOR_NAME = "kappa-codegen"
# 0.2: the ESO's third state is eta / b [N m]; 0.3: innovation limit; 0.4: fixed point rounds the
# torque bounds inward and has kappa_input_to_q / kappa_output_from_q; 0.5: the float step's sums
# and differences go through kappa_add / kappa_sub (exact_sums.c.j2)
GENERATOR_VERSION = "0.5.0"
NUMERIC_BACKENDS = ("float",)

#: step outputs computed per sample (kappa is computed by kappa_reduction_factor)
STEP_OUTPUTS = ("u", "state_next", "u_unc", "estimate")
#: the step's C inputs: casadi input name -> C expression for element e (format field {e})
STEP_INPUT_C = {
    "state": "s->xh[{e}]", "y": "in->y", "gyro": "in->gyro", "r": "in->r", "rd": "in->rd",
    "rdd": "in->rdd",
}
STEP_OUTPUT_C = {"u": "u", "state_next": "xn[{e}]", "u_unc": "out->u_unc", "estimate": "out->xh[{e}]"}
STEP_COMMENTS = {
    "u": "eq. 10-11 and 21: u = clamp(kappa_w u_unc, u_lo, u_hi)",
    "state_next": "ESO update for the next sample (eq. 41, discretised), torque u held over Ts; xh[2] = eta / b",
    "u_unc": "eq. 12: unconstrained torque",
    "estimate": "ESO estimate the law used at this sample (eq. 41-45); xh[2] = eta / b [N m]",
}
#: what the derived constants are, by name prefix or name (comments only)
DERIVED_DOCS = {
    "law_k_e": "2 / (b h^2): gain on e = y - r (eq. 12)",
    "law_k_v": "2 / (b h): gain on x2 - r' (eq. 12)",
    "law_k_a": "1 / b: gain on r'' (eq. 12; eta / b is the ESO's third state)",
    "law_kappa_w": "1 / (1 + 4 w / (h^4 b^2)) (eq. 11)",
    "u_lo": "lower torque bound max(U_min, -limit) (eq. 21)",
    "u_hi": "upper torque bound min(U_max, limit) (eq. 21)",
    "obs_": "ESO discretisation constant (eq. 41-45)",
}
DERIVED_UNITS = {"law_k_e": "N m/rad", "law_k_v": "N m s/rad", "law_k_a": "N m s^2/rad",
                 "u_lo": "N m", "u_hi": "N m", "obs_ts": "s",
                 "obs_half_ts": "s"}


@dataclass(frozen=True)
class EmittedFunctions:
    """The three Functions that become C, and the controller they come from."""

    controller: Controller
    derived: ca.Function
    step: ca.Function  # controller.step restricted to STEP_OUTPUTS
    kappa: ca.Function  # (u, u_unc, derived) -> kappa of eq. 22


def emitted_functions(spec: PlantSpec, options: ControllerOptions | None = None) -> EmittedFunctions:
    controller = Controller(spec, options)
    step = controller.step
    symbols = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    results = step(*symbols)
    keep = [step.index_out(name) for name in STEP_OUTPUTS]
    step_c = ca.Function("kappa_step", symbols, [results[i] for i in keep],
                         [step.name_in(i) for i in range(step.n_in())], list(STEP_OUTPUTS),
                         {"live_variables": False})
    u, u_unc = ca.SX.sym("u"), ca.SX.sym("u_unc")
    derived = ca.SX.sym("derived", len(controller.derived_names))
    kappa_w = derived[controller.derived_names.index("law_kappa_w")]
    kappa = control_law.reduction_factor(u, u_unc, kappa_w)
    kappa_fn = ca.Function("kappa_reduction_factor", [u, u_unc, derived], [kappa],
                           ["u", "u_unc", "derived"], ["kappa"])
    return EmittedFunctions(controller, controller.derived, step_c, kappa_fn)


def check_spec_ops(spec: PlantSpec) -> None:
    """Raise UnsupportedOpError if the spec's ode uses an operation the emitter lacks."""
    symbols = [spec.position, spec.velocity, spec.torque, spec.physical_symbols]
    fn = ca.Function(f"{spec.name}_ode", symbols, [spec.acceleration], ["position", "velocity", "torque", "physical"],
                     ["x2_dot"], {"live_variables": False})
    sx_ops.from_function(fn, context=f"{spec.label}: ode[1] (x2')")


# --------------------------------------------------------------------------- C fragments
def c_macro(name: str) -> str:
    """A C macro name from a spec name (both back ends name their constants this way)."""
    return re.sub(r"[^A-Za-z0-9]+", "_", name).upper()


_C_ESCAPES = {"\\": "\\\\", '"': '\\"', "?": "\\?", "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _c_string(text: str) -> str:
    """A C string literal holding `text` exactly (UTF-8), in printable ASCII: quotes, backslashes,
    ? (trigraphs) and control characters escaped, other bytes as three-digit octal escapes (a hex
    escape would swallow the hex digits after it)."""
    out = []
    for ch in text:
        if ch in _C_ESCAPES:
            out.append(_C_ESCAPES[ch])
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            out.extend(f"\\{byte:03o}" for byte in ch.encode("utf-8"))
    return '"' + "".join(out) + '"'


def c_comment(text: str) -> str:
    """`text` made safe inside a one-line C block comment, whatever characters it holds.

    Control characters (newlines too) become spaces; "*/" and "/*" get a space between their
    characters (the comment cannot end early, and -Wcomment has nothing to say); "??" gets one too
    (no trigraph); a backslash is never last (no line splice); anything outside printable ASCII
    is written <U+XXXX>, so generated files stay ASCII (no bidi controls, no encoding questions).
    """
    text = "".join(ch if " " <= ch <= "~" else " " if ch.isspace() or ord(ch) < 32 or ord(ch) == 127
                   else f"<U+{ord(ch):04X}>" for ch in text)
    text = re.sub(r"/(?=\*)", "/ ", text)
    text = re.sub(r"\*(?=/)", "* ", text)
    text = re.sub(r"\?(?=\?)", "? ", text)
    return text + " " if text.endswith("\\") else text


def derived_doc(name: str) -> str:
    """What a derived constant is (DERIVED_DOCS, by name or name prefix), for comments."""
    if name in DERIVED_DOCS:
        return DERIVED_DOCS[name]
    for prefix, doc in DERIVED_DOCS.items():
        if prefix.endswith("_") and name.startswith(prefix):
            return doc
    return "derived constant"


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


def build_context(spec: PlantSpec, options: ControllerOptions, fns: EmittedFunctions,
                  numeric: str = "float") -> dict:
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
        comments={o: STEP_COMMENTS[p.name] for o, p in enumerate(step_ops.outputs)},
        unit_inputs=unit_inputs, clamp_guard="u_unc", exact_sums=True,
    )
    kappa_ops = sx_ops.from_function(fns.kappa, f"spec {spec.name!r}: kappa")
    kappa_code = float_c.emit(
        kappa_ops, _inputs_map(kappa_ops, {"u": "u", "u_unc": "u_unc"}, derived_names),
        {(0, 0): "kappa"}, comments={0: "eq. 22: kappa = u / u_unc, kappa_w where u_unc = 0"},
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
            "default_macro": f"{base}_DEFAULT", "min": float_c.c_float(t.min, f"{t.name} min"),
            "max": float_c.c_float(t.max, f"{t.name} max"),
            "default": float_c.c_float(t.default, f"{t.name} default"),
            "unit": c_comment(t.unit) or "-", "kind": t.kind, "is_int": t.kind == "int", "doc": c_comment(t.doc),
            "armed": t.armed, "armed_macro": f"{base}_ARMED", "armed_code": ARMED.value(t.armed),
        })
    ranges = [{"macro": f"KAPPA_RANGE_{c_macro(name)}", "min": float_c.c_float(r.min), "max": float_c.c_float(r.max),
               "unit": c_comment(r.unit), "doc": c_comment(r.doc or name)} for name, r in sorted(spec.ranges.items())]
    derived = [{"name": n, "doc": c_comment(derived_doc(n)), "unit": DERIVED_UNITS.get(n, "")}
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
        "spec_name_c": _c_string(spec.name),
        "spec_doc": c_comment(spec.doc),
        "spec_hash": spec.hash,
        "spec_hash32": f"0x{spec.hash32:08X}UL",
        "numeric": numeric,
        "options": options,
        "options_label": options.label,
        "discretisation_c": _c_string(options.discretisation),
        "model_assisted": int(options.model_assisted),
        "velocity_gyro": int(options.velocity_source == "gyro"),
        "innovation_limit_c": float_c.c_float(options.innovation_limit or 0.0, "innovation_limit"),
        "innovation_limit_doc": "none" if options.innovation_limit is None else f"{options.innovation_limit:g} rad",
        "b_nominal": float_c.c_float(spec.b_nominal, "b"),
        "units": {role: c_comment(unit) for role, unit in spec.units.items()},
        "u_min": float_c.c_float_toward_zero(lo, "U_min"),
        "u_max": float_c.c_float_toward_zero(hi, "U_max"),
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
def template_environment() -> jinja2.Environment:
    """The project's Jinja2 environment (codegen.templating)."""
    return templating.environment()


C_TEMPLATES = {
    "kappa_config.h": "kappa_config.h.j2",
    "kappa_controller.h": "kappa_controller.h.j2",
    "kappa_controller.c": "kappa_controller.c.j2",
}


def render(spec: PlantSpec, options: ControllerOptions | None = None, numeric: str = "float") -> dict[str, str]:
    """File name -> content of every generated file (nothing written)."""
    if numeric not in NUMERIC_BACKENDS:
        raise KappaError(f"numeric back end {numeric!r} is not available; choose from {', '.join(NUMERIC_BACKENDS)}")
    spec = spec.validate()
    options = (options or ControllerOptions()).validate()
    check_spec_ops(spec)
    fns = emitted_functions(spec, options)
    context = build_context(spec, options, fns, numeric)
    env = template_environment()
    files = {name: env.get_template(template).render(**context) for name, template in C_TEMPLATES.items()}
    doc = manifest.build_manifest(spec, options, fns.controller, numeric=numeric,
                                  generator=GENERATOR_NAME, generator_version=GENERATOR_VERSION,
                                  files=files)
    files["kappa_manifest.json"] = manifest.dumps(doc)
    return files


def generate(spec: PlantSpec, options: ControllerOptions | None = None, out_dir: Path | str | None = None,
             numeric: str = "float") -> dict[str, Path]:
    """Render and write the generated files into `out_dir` (default firmware/generated/).

    Files whose content is unchanged are not rewritten. Returns file name -> path.
    """
    files = render(spec, options, numeric)  # any error before anything is written
    return write_files(files, Path(out_dir) if out_dir is not None else paths.default_generate_dir())


def write_files(files: dict[str, str], out: Path) -> dict[str, Path]:
    """Write name -> text into `out`, each atomically, leaving unchanged files untouched."""
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, text in files.items():
        path = out / name
        if not path.exists() or path.read_text() != text:
            tmp = path.with_suffix(path.suffix + ".tmp")
            tmp.write_text(text)
            tmp.replace(path)
        written[name] = path
    return written


def differences(spec: PlantSpec, out_dir: Path | str, options: ControllerOptions | None = None,
                numeric: str = "float") -> list[str]:
    """Names of generated files that are missing from or differ in `out_dir` (empty: up to date)."""
    out = Path(out_dir)
    return [name for name, text in render(spec, options, numeric).items()
            if not (out / name).exists() or (out / name).read_text() != text]


def content_hash(files: dict[str, str], extra: Iterable[str] = ()) -> str:
    """SHA-256 over file names and contents (and `extra` strings): a build-cache key."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    for item in extra:
        h.update(item.encode() + b"\0")
    return h.hexdigest()
