"""The fixed-point back end: `generate_fixed(spec, options, out_dir) -> report`.

    report = generate_fixed(load_spec(), ControllerOptions(), "firmware/generated")

writes kappa_controller_fixed.h, kappa_controller_fixed.c and kappa_fixed.json (the manifest
fragment with every proven bound, format and saturation) into out_dir, next to the float back
end's kappa_config.h (written too if missing: the parameter ids, defaults and ranges both back
ends share). Nothing else is touched. `render_fixed` returns the same files without writing;
`format_report` prints the bound.

Pipeline: `codegen.fixed.design.FixedDesign` (ranges, word lengths, the bound), then
`codegen.fixed.fixed_c` (the step), `codegen.float_c` (the float setter and eq. 22), then the
templates fixed_header.j2 / fixed_source.j2, which only place the strings computed here.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kappa.codegen import backends, float_c, float_functions, quantities, templating
from kappa.codegen.backends import HostLibrary, Rendering
from kappa.codegen.c_format import c_comment, c_float, c_macro
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.generate import KAPPA_RESERVED
from kappa.codegen.errors import KappaError
from kappa.codegen.fixed import avr_asm, fixed_c
from kappa.codegen.fixed.design import FixedDesign, FixedOptions
from kappa.codegen.fixed.formats import Fmt, frac_bits
from kappa.codegen.fixed.primitives import primitive_sources
from kappa.codegen.fixed import progress
from kappa.codegen.fixed.program import TABLE_N
from kappa.codegen.spec import PlantSpec
from kappa.codegen.sx_ops import from_function

FILES = ("kappa_controller_fixed.h", "kappa_controller_fixed.c", "kappa_fixed.json")
SIGNALS = ("y", "gyro", "r", "rd", "rdd")
STATE_FIELDS = ("x1", "x2", "x3")
REPORT_VERSION = 1


@dataclass(frozen=True)
class FixedBuild:
    """The rendered files and what the C needs to be driven from Python (SIL, tests, bench)."""

    files: dict[str, str]
    report: dict
    design: FixedDesign
    context: dict  # what the templates got (the host shim, host_sources, reuses it)
    cached_from: Path | None = None  # the disk-cache entry it was read from (None: computed here)


def state_aliases(design: FixedDesign) -> dict[tuple[int, int], tuple[int, int]]:
    """The next ESO state overwrites the state input: output port -> input port."""
    ou, sp = design.out_port, design.port["state"]
    return {(ou["state_next"], e): (sp, e) for e in range(3)}


def assembly_step(design: FixedDesign, layout: avr_asm.Layout, marker: int | None = None
                  ) -> tuple[avr_asm.AsmStep | None, str]:
    """kappa_step_q as AVR assembly (None if off or not possible) and what the report says;
    layout: `step_layout`."""
    if not (design.fixed.step_asm and design.fixed.avr_asm):
        return None, "the C step (FixedOptions.step_asm off)"
    if design.fixed.saturate_inputs:
        return None, "the C step (the assembly does not clamp inputs: FixedOptions.saturate_inputs)"
    try:
        step = avr_asm.emit_step(design.chosen.program, layout, state_aliases(design), marker=marker)
    except avr_asm.AsmUnsupported as e:
        return None, f"the C step on the AVR too: {e}"
    return step, "AVR assembly generated from the same program (codegen.fixed.avr_asm)"


def saturation_box(design: FixedDesign, program, e: int) -> tuple[int, int]:
    """(lo_q, hi_q) the stored state element e is saturated to (program.aligned_saturation:
    inside the state box, which the proof assumes): kappa_state_init clamps to it too."""
    node = program.nodes[design.state_nodes(program)[e]]
    if node.kind == "sat":
        return node.lo_q, node.hi_q
    lo, hi = design.state_ranges[e]
    fmt = program.state_formats[e]
    return math.ceil(lo * 2.0 ** fmt.f), math.floor(hi * 2.0 ** fmt.f)


def step_layout(design: FixedDesign, program, dfmt: list[Fmt]) -> avr_asm.Layout:
    """Where kappa_step_q's assembly finds each field (the structs of kappa_controller_fixed.h):
    d's from Z, the rest at their offsets in kappa_q_t (bases s, in, out name the part)."""
    names = design.controller.derived_names
    ou = design.out_port
    out_ports = {"u": (ou["u"], 0), "u_unc": (ou["u_unc"], 0),
                 **{f"xh{e + 1}": (ou["estimate"], e) for e in range(3)}}
    structs = {
        "s": ("kappa_state_t", [(f, fmt.w // 8) for f, fmt in zip(STATE_FIELDS, program.state_formats)]),
        "d": ("kappa_derived_t", [(n, fmt.w // 8) for n, fmt in zip(names, dfmt)]),
        "in": ("kappa_input_q_t", [(n, 2) for n in SIGNALS]),   # int16_t each
        "out": ("kappa_output_q_t", [(f, program.nodes[program.outputs[p]].fmt.w // 8) for f, p in out_ports.items()]),
    }
    at = {base: avr_asm.struct_offsets(fields) for base, (_, fields) in structs.items()}
    q, start = {}, 0
    for base in ("s", "in", "out"):   # kappa_q_t: the three one after the other, all reached from Y
        q[base] = {name: (start + off, nb) for name, (off, nb) in at[base].items()}
        start += sum(nb for _, nb in structs[base][1])
    sp, dp = design.port["state"], design.port["derived"]
    inputs = {(sp, e): ("s", *q["s"][f]) for e, f in enumerate(STATE_FIELDS)}
    inputs.update({(dp, e): ("d", *at["d"][n]) for e, n in enumerate(names)})
    inputs.update({(design.port[n], 0): ("in", *q["in"][n]) for n in SIGNALS})
    outputs = {port: ("out", *q["out"][f]) for f, port in out_ports.items()}
    outputs.update({(ou["state_next"], e): ("s", *q["s"][f]) for e, f in enumerate(STATE_FIELDS)})
    fields = (tuple(("kappa_derived_t", name, off) for name, (off, _) in at["d"].items()) +
              tuple(("kappa_q_t", f"{base}.{name}", off) for base in q for name, (off, _) in q[base].items()))
    names = {(base, off): f"q->{base}.{name}" for base in ("s", "out") for name, (off, _) in q[base].items()}
    return avr_asm.Layout(inputs, outputs, q["out"]["u"], fields, names, derived_signs(design, dfmt))


def derived_signs(design: FixedDesign, dfmt: list[Fmt]) -> dict[tuple[int, int], int]:
    """Derived constants whose quantised integer has a proven sign: +1 never negative, -1 never
    positive. The setter's float value is within its error of the real range, and rounds to
    0 within half a step of it (nearest; the torque bounds round toward zero)."""
    ranges, errors = design.derived_ranges
    out = {}
    for e, (iv, fmt) in enumerate(zip(ranges, dfmt)):
        err, half = float(np.max(errors[e])), 0.5 * fmt.lsb
        if float(np.max(iv.hi)) + err < half:
            out[(design.port["derived"], e)] = -1
        elif float(np.min(iv.lo)) - err > -half:
            out[(design.port["derived"], e)] = 1
    return out


def _drift_by_node(design: FixedDesign, program) -> list[dict]:
    """The largest terms of the drift bound: node, its rounding, its gain, their product."""
    gains, local = design.drift_gains(program), design.local_rounding(program)
    terms = sorted(((gains[i] * local[i], i) for i in range(len(gains)) if gains[i] * local[i] > 0), reverse=True)
    return [{"node": i, "name": program.nodes[i].name, "kind": program.nodes[i].kind,
             "format": program.nodes[i].fmt.describe(),
             "rounding": _r(float(local[i])), "gain": _r(float(gains[i])), "term": _r(float(t))}
            for t, i in terms[:8]]


def _state_unit(spec: PlantSpec, e: int) -> str:
    """The stored state element's unit, and what it is where its name does not say: "N m (eta / b)"."""
    q = quantities.STATE[e]
    return q.unit(spec) if q.doc == q.dimension else f"{q.unit(spec)} ({q.doc})"


def _q(fmt: Fmt) -> str:
    return fmt.describe()


def _lit(x: float) -> str:
    return c_float(x)


def _lsb(fmt: Fmt) -> str:
    return c_float(math.ldexp(1.0, -fmt.f))


def _scale(fmt: Fmt) -> str:
    return c_float(math.ldexp(1.0, fmt.f))


def derived_formats(design: FixedDesign, program) -> list[Fmt]:
    """The format of every derived constant: the step's where it reads it, else 32 bits."""
    d = design.port["derived"]
    ranges, errors = design.derived_ranges
    out = []
    for e, iv in enumerate(ranges):
        fmt = program.input_formats.get((d, e))
        if fmt is None:
            mag = float(np.max(iv.mag) + np.max(errors[e]))
            fmt = Fmt(32, frac_bits(mag * (1 + 2.0**-12), 32))
        out.append(fmt)
    return out


def signal_formats(design: FixedDesign, program) -> dict[str, Fmt]:
    out = {}
    for name in SIGNALS:
        i = design.port[name]
        fmt = program.input_formats.get((i, 0))
        if fmt is None:
            lo, hi = design.signal_range(name)
            fmt = Fmt(16, frac_bits(max(abs(lo), abs(hi)), 16))
        out[name] = fmt
    return out


def render_fixed(spec: PlantSpec, options: ControllerOptions | None = None,
                 fixed: FixedOptions | None = None) -> FixedBuild:
    """Analyse, emit and render; nothing is written. Raises RangeError / UnsupportedOpError."""
    design = FixedDesign(spec, options, fixed)
    analysis = design.chosen
    program = analysis.program
    controller = design.controller
    names = controller.derived_names
    dfmt = derived_formats(design, program)
    sfmt = signal_formats(design, program)
    state_fmt = program.state_formats

    # ----------------------------------------------------------------- the step
    inputs = {}
    sp, dp = design.port["state"], design.port["derived"]
    saturate = design.fixed.saturate_inputs
    pre_lines = []
    for name in SIGNALS:
        i = design.port[name]
        if (i, 0) not in program.input_formats:
            continue
        if saturate:
            m = f"KAPPA_Q_{c_macro(name)}"
            pre_lines.append(f"const int16_t {name} = (q->in.{name} < {m}_MIN_Q) ? (int16_t){m}_MIN_Q :"
                             f" ((q->in.{name} > {m}_MAX_Q) ? (int16_t){m}_MAX_Q : q->in.{name});")
            inputs[(i, 0)] = name
        else:
            inputs[(i, 0)] = f"q->in.{name}"
    for e in range(3):
        inputs[(sp, e)] = f"q->s.{STATE_FIELDS[e]}"
    for e, n in enumerate(names):
        inputs[(dp, e)] = f"d->{n}"
    ou = design.out_port
    outputs = {(ou["u"], 0): "q->out.u", (ou["u_unc"], 0): "q->out.u_unc"}
    for e in range(3):
        outputs[(ou["estimate"], e)] = f"q->out.xh{e + 1}"
        outputs[(ou["state_next"], e)] = f"q->s.{STATE_FIELDS[e]}"
    comments = {ou["u"]: "eq. 10-11 and 21: u = clamp(kappa_w u_unc, u_lo, u_hi)",
                ou["state_next"]: "ESO update for the next sample (eq. 41, discretised), saturated to the state box",
                ou["u_unc"]: "eq. 12: unconstrained torque (u = clamp(kappa_w u_unc))",
                ou["estimate"]: "ESO estimate the law used at this sample (eq. 41-45)"}
    step = fixed_c.emit(program, inputs, outputs, comments, avr_asm=design.fixed.avr_asm,
                        aliases=state_aliases(design))
    layout = step_layout(design, program, dfmt)
    progress.report("AVR assembly step", 0, 1)
    step_asm, step_asm_note = assembly_step(design, layout)
    progress.report("C sources", 0, 1)
    out_nodes = {
        "u": program.outputs[(ou["u"], 0)], "u_unc": program.outputs[(ou["u_unc"], 0)],
        **{f"xh{e + 1}": program.outputs[(ou["estimate"], e)] for e in range(3)},
    }
    out_fmt = {k: program.nodes[i].fmt for k, i in out_nodes.items()}

    # ----------------------------------------------------------------- the setter (float)
    derived_ops = from_function(controller.derived, design.context)
    tunable_in = {(0, j): f"p->values[KAPPA_PARAM_{c_macro(t.name)}]" for j, t in enumerate(spec.tunables)}
    derive = float_c.emit(derived_ops, tunable_in, {(0, e): f"c[{e}]" for e in range(len(names))})
    quantise = []
    lo_b, hi_b = spec.input_bounds
    for e, (n, fmt) in enumerate(zip(names, dfmt)):
        if n not in ("u_lo", "u_hi"):
            quantise.append(f"d->{n} = ({fmt.ctype})kappa_quantise(c[{e}], {_scale(fmt)}, {fmt.qmax}L);"
                            f"   /* {_q(fmt)} */")
            one = design.unit_cap((design.port["derived"], e), fmt)
            if one is not None:
                quantise.append(f"if (d->{n} > {one}L) {{ d->{n} = {one}L; }}   /* never above 1, as proven:"
                                " 1 is then its top bytes alone */")
            continue
        # toward zero, in whole steps of the torque output: |u| never passes the limit (eq. 21)
        bound_step = design.torque_bound_step(program, fmt)  # 2^shift
        coarse = Fmt(fmt.w, fmt.f - (bound_step.bit_length() - 1))  # the torque output's resolution
        times = f" * {bound_step}L" if bound_step > 1 else ""
        quantise.append(f"d->{n} = ({fmt.ctype})(kappa_quantise_inward(c[{e}], {_scale(coarse)},"
                        f" {fmt.qmax // bound_step}L){times});   /* {_q(fmt)}, a multiple of {bound_step} */")
        if n == "u_hi":
            q = math.floor(hi_b * 2.0 ** coarse.f) * bound_step
            quantise.append(f"if (d->u_hi > {q}L) {{ d->u_hi = ({fmt.ctype}){q}L; }}   /* eq. 3: never above U_max */")
        else:
            q = math.ceil(lo_b * 2.0 ** coarse.f) * bound_step
            quantise.append(f"if (d->u_lo < {q}L) {{ d->u_lo = ({fmt.ctype})({q}L); }}   /* eq. 3: never below U_min */")

    # ----------------------------------------------------------------- float API and eq. 22
    y0_slope = controller.initial_state(1.0) - controller.initial_state(0.0)
    y0_offset = controller.initial_state(0.0)
    state_init = []
    for e, fmt in enumerate(state_fmt):
        lo_q, hi_q = saturation_box(design, program, e)
        expr = "y" if y0_slope[e] == 1.0 else f"{_lit(y0_slope[e])} * y"
        if y0_slope[e] == 0.0:
            expr = "0.0f"
        if y0_offset[e] != 0.0:
            expr = f"{expr} + {_lit(y0_offset[e])}"
        v = f"kappa_quantise({expr}, {_scale(fmt)}, {fmt.qmax}L)"
        state_init.append(f"{{ const int32_t q = {v};")
        state_init.append(f"  s->{STATE_FIELDS[e]} = ({fmt.ctype})((q < {lo_q}L) ? {lo_q}L : ((q > {hi_q}L) ? {hi_q}L : q)); }}")
    used = [n for n in SIGNALS if (design.port[n], 0) in program.input_formats]
    finite_check = " && ".join(f"kappa_finite(in->{n})" for n in used) or "true"
    convert_in = []
    for n in SIGNALS:
        if n in used:
            m = f"KAPPA_Q_{c_macro(n)}"
            convert_in.append(f"q->{n} = kappa_input_q(in->{n}, {m}_FRAC, {m}_MIN_Q, {m}_MAX_Q);")
        else:
            convert_in.append(f"q->{n} = 0;   /* not read by this controller */")
    # outputs: the integer to float (rounded to nearest), then an exact scaling by 2^-frac
    for name, fmt in [*out_fmt.items(), *zip(STATE_FIELDS, state_fmt)]:
        if not -96 <= fmt.f <= 126:
            raise KappaError(f"{name}: {fmt.describe()} has a fraction length outside [-96, 126], which"
                                  " kappa_q_to_float's exponent shift does not cover")
    convert_out = [f"out->u = kappa_q_to_float(o->u, {out_fmt['u'].f});",
                   f"out->u_unc = kappa_q_to_float(o->u_unc, {out_fmt['u_unc'].f});"]
    convert_out += [f"out->xh[{e}] = kappa_q_to_float(o->xh{e + 1}, {out_fmt[f'xh{e + 1}'].f});" for e in range(3)]
    hold = [f"out->xh[{e}] = kappa_q_to_float(s->{STATE_FIELDS[e]}, {state_fmt[e].f});" for e in range(3)]
    kappa_ops = from_function(controller.reduction_factor_function, design.context)
    kd = kappa_ops.input_index("derived")
    kin = {(kappa_ops.input_index("u"), 0): "u", (kappa_ops.input_index("u_unc"), 0): "u_unc"}
    for e, (n, fmt) in enumerate(zip(names, dfmt)):
        kin[(kd, e)] = f"((float)d->{n} * {_lsb(fmt)})"
    kappa = float_c.emit(kappa_ops, kin, {(0, 0): "kappa"},
                         comments={0: "eq. 22: kappa = u / u_unc, kappa_w where u_unc = 0"},
                         reserved=KAPPA_RESERVED)
    # where the step did not clamp, kappa is kappa_w exactly: u = kappa_w u_unc as the law computes
    # it, whatever the separate roundings of u and u_unc (their ratio was 0.67 at a small u_unc)
    kappa_of = {n: f"((float)d->{n} * {_lsb(fmt)})" for n, fmt in zip(names, dfmt)
                if n in ("u_lo", "u_hi", "law_kappa_w")}
    libm = sorted(derive.libm | kappa.libm | {"lroundf"})  # lroundf: kappa_quantise at set time

    # ----------------------------------------------------------------- report and context
    report = build_report(design, analysis, dfmt, sfmt, out_fmt)
    report["avr_step"] = step_asm_note
    # units (codegen.quantities): the float header's, so both say the same of each value
    unit_of = {q.name: c_comment(q.unit(spec)) for q in quantities.INPUTS + quantities.OUTPUTS}
    unit_of.update({f"xh{e + 1}": c_comment(q.unit(spec)) for e, q in enumerate(quantities.STATE)})
    formats = []
    for n in SIGNALS:
        formats.append({"macro": f"KAPPA_Q_{c_macro(n)}", "frac": sfmt[n].f, "q": _q(sfmt[n]),
                        "doc": f"input {n}", "unit": unit_of[n]})
    for k, fmt in out_fmt.items():
        formats.append({"macro": f"KAPPA_Q_{c_macro(k)}", "frac": fmt.f, "q": _q(fmt), "doc": f"output {k}",
                        "unit": unit_of[k]})
    for e, fmt in enumerate(state_fmt):
        formats.append({"macro": f"KAPPA_Q_{STATE_FIELDS[e].upper()}", "frac": fmt.f, "q": _q(fmt),
                        "doc": f"ESO state {STATE_FIELDS[e]}", "unit": c_comment(quantities.STATE[e].unit(spec))})
    signals = []
    for n in SIGNALS:
        lo, hi = design.signal_range(n)
        f = sfmt[n]
        signals.append({"name": n, "macro": f"KAPPA_Q_{c_macro(n)}", "q": _q(f),
                        "lo_q": max(math.ceil(lo * 2.0 ** f.f), -f.qmax), "hi_q": min(math.floor(hi * 2.0 ** f.f), f.qmax)})
    derived_ctx = [{"name": n, "ctype": f.ctype, "q": _q(f),
                    "doc": c_comment(quantities.derived(n).with_unit(spec))} for n, f in zip(names, dfmt)]
    state_ctx = []
    for e, f in enumerate(state_fmt):
        lo_q, hi_q = saturation_box(design, program, e)
        state_ctx.append({"field": STATE_FIELDS[e], "ctype": f.ctype, "q": _q(f),
                          "lo": f"{f.value(lo_q):.6g}", "hi": f"{f.value(hi_q):.6g}",
                          "box_lo": f"{design.state_ranges[e][0]:.6g}", "box_hi": f"{design.state_ranges[e][1]:.6g}",
                          "unit": c_comment(_state_unit(spec, e))})
    outputs_q = [{"field": "u", "ctype": out_fmt["u"].ctype, "q": _q(out_fmt["u"]),
                  "doc": c_comment(quantities.OUTPUTS[0].with_unit(spec, "applied torque (eq. 21)"))},
                 {"field": "u_unc", "ctype": out_fmt["u_unc"].ctype, "q": _q(out_fmt["u_unc"]),
                  "doc": c_comment(quantities.OUTPUTS[1].with_unit(spec, "unconstrained torque (eq. 12)"))}]
    outputs_q += [{"field": f"xh{e + 1}", "ctype": out_fmt[f"xh{e + 1}"].ctype, "q": _q(out_fmt[f"xh{e + 1}"]),
                   "doc": c_comment(f"ESO estimate x{e + 1}: {q.with_unit(spec)}")}
                  for e, q in enumerate(quantities.STATE)]
    tables = []
    for name, values in step.tables:
        rows = [", ".join(str(v) for v in values[i:i + 12]) + "," for i in range(0, len(values), 12)]
        doc = ("sin(2 pi i / 256), Q1.14" if "sin" in name else "tanh(-8 + i / 16), Q1.14")
        tables.append({"name": name, "size": len(values), "rows": rows, "doc": doc})
    bounds = report["bounds"]
    params = []
    for t in spec.tunables:
        base = f"KAPPA_{c_macro(t.name)}"
        params.append({"id_macro": f"KAPPA_PARAM_{c_macro(t.name)}", "min_macro": f"{base}_MIN",
                       "max_macro": f"{base}_MAX", "default_macro": f"{base}_DEFAULT", "is_int": t.kind == "int"})
    context = {
        "generator": backends.GENERATOR_NAME, "generator_version": backends.GENERATOR_VERSION,
        "spec_name": spec.name, "spec_doc": c_comment(spec.doc), "spec_hash": spec.hash,
        "spec_hash32": f"0x{spec.hash32:08X}UL", "options_label": design.options.label,
        "bound_u_all": f"{bounds['u']['all']:.3g}", "bound_u_default": f"{bounds['u']['default']:.3g}",
        "bound_u_float_all": f"{bounds['u_float_api']['all']:.3g}",
        "bound_u_all_c": _lit(bounds["u"]["all"]), "bound_u_float_all_c": _lit(bounds["u_float_api"]["all"]),
        "formats": formats, "signals": signals, "derived": derived_ctx, "derived_count": len(names),
        "state": state_ctx, "outputs_q": outputs_q, "u_ctype": out_fmt["u"].ctype,
        "needs_math_h": bool(libm), "libm": libm, "tables": tables, **quantities.float_api_context(spec),
        **float_functions.template_context(derive.helpers | kappa.helpers),
        "primitives": primitive_sources(step.primitives, design.fixed.avr_asm) + list(step.shifts),
        "derive_lines": derive.lines, "quantise_lines": quantise, "params": params,
        "state_init_lines": state_init, "step_lines": pre_lines + list(step.lines),
        "finite_check": finite_check, "hold_lines": hold, "convert_in_lines": convert_in,
        "convert_out_lines": convert_out, "kappa_lines": kappa.lines,
        "kappa_u_lo": kappa_of["u_lo"], "kappa_u_hi": kappa_of["u_hi"], "kappa_w": kappa_of["law_kappa_w"],
        "step_asm": step_asm.c_strings() if step_asm else [],
        "step_asm_lines": list(step_asm.lines) if step_asm else [],   # (for the bench's path count)
        "offset_checks": layout.fields if step_asm else [],
    }
    env = templating.environment()
    files = {
        "kappa_controller_fixed.h": env.get_template("fixed_header.j2").render(**context),
        "kappa_controller_fixed.c": env.get_template("fixed_source.j2").render(**context),
    }
    report["files"] = {n: _sha(t) for n, t in sorted(files.items())}
    files["kappa_fixed.json"] = json.dumps(report, indent=2, ensure_ascii=True) + "\n"
    context["signal_names"] = list(SIGNALS)
    return FixedBuild(files, report, design, context)


_BUILDS: dict[tuple, FixedBuild] = {}


def cached_build(spec: PlantSpec, options: ControllerOptions | None = None,
                 fixed: FixedOptions | None = None) -> FixedBuild:
    """render_fixed, once per (spec, options, fixed options): remembered in the process and
    on disk (`codegen.fixed.cache`: a second generate, sil or pil with the same inputs, or
    another test worker, reads the design and the emitted step instead of searching again)."""
    from kappa.codegen.fixed import cache

    options = (options or ControllerOptions()).validate()
    fixed = fixed or FixedOptions()
    key = (spec.hash, options, repr(fixed))
    if key not in _BUILDS:
        _BUILDS[key], _ = cache.cached_fixed_build(spec, options, fixed, render_fixed)
    return _BUILDS[key]


def forget_builds() -> None:
    """Drop the builds `cached_build` remembers in this process (the disk cache stays)."""
    _BUILDS.clear()


def _sha(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()


def _r(x: float, digits: int = 6) -> float:
    """A float for the JSON: rounded up in its last printed digit (a bound stays a bound)."""
    if x == 0 or not math.isfinite(x):
        return float(x)
    e = math.floor(math.log10(abs(x))) - digits + 1
    return math.copysign(math.ceil(abs(x) / 10.0**e) * 10.0**e, x)


def build_report(design: FixedDesign, analysis, dfmt, sfmt, out_fmt) -> dict:
    """The manifest fragment: bounds, formats, saturation, overflow proof, assumptions."""
    program, errors, ferr = analysis.program, analysis.errors, analysis.errors_float_api
    d = design.default_box
    spec = design.spec
    u = design.u_node(program)
    drift = design.accumulated_u_error(analysis)

    def pair(arr) -> dict:
        return {"all": _r(float(np.max(arr))), "default": _r(float(arr[d]))}

    state = []
    for e, node in enumerate(design.state_nodes(program)):
        sat_lo, sat_hi = errors.saturation[node]
        sat = np.maximum(np.abs(sat_lo), np.abs(sat_hi))
        real = errors.real[node]
        box = design.state_ranges[e]
        state.append({
            "name": STATE_FIELDS[e], "format": _q(program.nodes[node].fmt),
            "declared_box": [box[0], box[1]],
            "one_step_image": [_r(float(np.min(real.lo))), _r(float(np.max(real.hi)))],
            "image_at_default": [_r(float(real.lo[d])), _r(float(real.hi[d]))],
            "invariant": bool(np.min(real.lo) >= box[0] and np.max(real.hi) <= box[1]),
            "arithmetic_bound": pair(errors.arithmetic_bound(node)),
            "saturation_part": pair(sat),
            "total_bound": pair(errors.bound(node)),
        })
    ou = design.out_port
    estimate = []
    for e in range(3):
        node = program.outputs[(ou["estimate"], e)]
        estimate.append({"name": f"xh{e + 1}", "format": _q(program.nodes[node].fmt),
                         "bound": pair(errors.bound(node))})
    unc = program.outputs[(ou["u_unc"], 0)]
    checks = analysis.checks
    tight = min(checks, key=lambda c: c.headroom_bits)
    nodes = []
    for i, n in enumerate(program.nodes):
        r = errors.real[i]
        nodes.append({"node": i, "name": n.name, "kind": n.kind + (f" {n.prim}" if n.prim else ""), "op": n.op,
                      "format": _q(n.fmt), "range": [_r(float(np.min(r.lo))), _r(float(np.max(r.hi)))],
                      "error": _r(float(np.max(errors.bound(i)))),
                      **({"rounding": n.rounding} if n.post < 0 else {})})
    invariant = all(s["invariant"] for s in state)
    saturating = [{"where": f"stored ESO state {s['name']}", "why":
                   f"one step from the box can reach {s['one_step_image']} (declared {s['declared_box']})"}
                  for s in state if not s["invariant"]]
    if design.fixed.saturate_inputs:
        saturating.append({"where": "kappa_step_q inputs", "why": "clamped to their declared ranges (the proof's "
                           "premise; a no-op for inputs that respect the spec)"})
    saturating.append({"where": "kappa_step float inputs", "why": "rounded and clamped to their declared ranges"})
    tunables = {n: list(b) for n, b in design.tunable_bounds.items()}
    # the torque bound per cell of each tunable (max over the other tunables): where it is useful
    ubound = errors.bound(u)[:-1]
    box = design.tunable_boxes
    by_tunable = {}
    for n in design.tunable_dims:
        edges = sorted(set(box.lo[n][:-1].tolist()) | set(box.hi[n][:-1].tolist()))
        cells = []
        for lo_e, hi_e in zip(edges[:-1], edges[1:]):
            sel = (box.lo[n][:-1] == lo_e) & (box.hi[n][:-1] == hi_e)
            if sel.any():
                cells.append({"range": [_r(lo_e), _r(hi_e)], "u_bound": _r(float(np.max(ubound[sel])))})
        by_tunable[n] = cells
    within = ubound <= design.u_budget
    return {
        "report_version": REPORT_VERSION,
        "spec": {"name": spec.name, "hash": spec.hash},
        "options": design.options.label,
        "fixed_options": {"state_margin": design.fixed.state_margin,
                          "u_budget_fraction": design.fixed.u_budget_fraction,
                          "budget_scope": design.fixed.budget_scope, "splits": dict(design.fixed.splits),
                          "drift_budget_fraction": design.fixed.drift_budget_fraction,
                          "saturate_inputs": design.fixed.saturate_inputs, "avr_asm": design.fixed.avr_asm,
                          "saturation_give": design.fixed.saturation_give},
        "box": {"signals": {n: list(design.signal_range(n)) for n in SIGNALS},
                "state": {STATE_FIELDS[e]: list(b) for e, b in enumerate(design.state_ranges)},
                "state_saturation": {STATE_FIELDS[e]: [fmt.value(q) for q in saturation_box(design, program, e)]
                                     for e, fmt in enumerate(program.state_formats)},
                "tunables": tunables, "tunable_boxes": design.n_boxes - 1,
                "default_tunables": {n: spec.tunable(n).default for n in design.tunable_dims}},
        "bounds": {
            "u": pair(errors.bound(u)),
            "u_float_api": pair(ferr.bound(u)),
            "u_budget": _r(design.u_budget),
            "u_drift_from_state_rounding": {
                "default": _r(drift), "budget": _r(design.u_budget * (design.fixed.drift_budget_fraction or 0)
                                                   / design.fixed.u_budget_fraction),
                "gains_per_state_unit": [_r(float(g)) for g in design.accumulation_gains],
                "per_step_rounding": [_r(float(x)) for x in design.rounding_only_state_error(program)],
                "by_node": _drift_by_node(design, program),
                "torque_rounding": _r(design.rounding_only_u_error(program)),
                "meaning": ("bound of the persistent torque offset at the default tunables: every rounding, "
                            "made at every step, followed along its own path into the stored state and "
                            "through the ESO's error dynamics (l1 gain; inputs and applied torque the same "
                            "for the fixed and the real controller), plus the torque's own rounding, which "
                            "a slowly moving torque repeats like a bias"),
            },
            "u_unc": pair(errors.bound(unc)),
            "u_by_tunable": by_tunable,
            "u_within_budget_fraction_of_boxes": round(float(np.mean(within)), 4),
            "estimate": estimate,
            "state": state,
            "meaning": ("one step, exact stored state and derived constants as quantised at set time: "
                        "|fixed - real| over every input in its declared range, every state in the ESO "
                        "box and every tunable in [min, max] ('all') or at the defaults ('default'). "
                        "State bounds split into arithmetic and the saturation to the box."),
        },
        "ranges_consistent": invariant,
        "overflow": {"proved": all(c.ok for c in checks), "containers_checked": len(checks),
                     "least_headroom_bits": round(tight.headroom_bits, 3),
                     "least_headroom_at": f"node {tight.node} {tight.what}"},
        "saturating_arithmetic": saturating,
        "formats": {
            "inputs": {n: _q(f) for n, f in sfmt.items()},
            "outputs": {n: _q(f) for n, f in out_fmt.items()},
            "state": {STATE_FIELDS[e]: _q(f) for e, f in enumerate(program.state_formats)},
            "derived": {n: _q(f) for n, f in zip(design.controller.derived_names, dfmt)},
            "nodes": nodes,
        },
        "products": {p: program.count("mul", p) for p in ("m16", "m32x16", "m32x32")}
        | {"m32x16 with a 24-bit factor": sum(1 for n in program.nodes if n.kind == "mul" and any(n.fits24))},
        "tables": {n.kind: {"entries": TABLE_N + 1, "format": "Q1.14"} for n in program.nodes
                   if n.kind in ("sin", "cos", "tanh")},
        "cost_model_cycles": round(analysis.cost, 1),
        "assumptions": [
            f"derived constants: float32 setter, library functions within {float_c.LIBM_ULPS:g} UNIT (as"
            f" codegen.float_c; {', '.join(float_functions.HELPERS)} are codegen.float_functions',"
            f" within {max(float_functions.ERROR_UNITS.values()):g}), rounded to nearest"
            " (half away from zero); u_lo and u_hi toward zero, in whole LSBs of the torque output",
            "float API inputs: x 2^frac rounded half away from zero (from the float's bits), saturated to the declared range",
            "C: arithmetic right shift of negative values; unsigned-to-signed conversion wraps",
            "kappa = u / u_unc (eq. 22) is computed in float outside the step and is not bounded here",
        ],
    }


def generate_fixed(spec: PlantSpec, options: ControllerOptions | None = None, out_dir: Path | str | None = None,
                   fixed: FixedOptions | None = None) -> dict:
    """Write the fixed-point files into out_dir (default firmware/generated/), and the float back
    end's kappa_config.h where missing; return the report (`FixedBackend` through codegen.backends)."""
    return backends.generate(spec, options, out_dir, FixedBackend(fixed)).rendering.report


def format_report(report: dict) -> str:
    """A few lines for the terminal: the bounds the generator proved."""
    b = report["bounds"]
    lines = [
        f"fixed point, spec {report['spec']['name']} ({report['options']}):",
        f"  |u - u_real| <= {b['u']['all']:.3g} N m over the whole box and tunable range"
        f" ({b['u']['default']:.3g} at the defaults; float API {b['u_float_api']['all']:.3g});"
        f" budget {b['u_budget']:.3g}",
        f"  torque drift the stored state's rounding can build up over time <= {b['u_drift_from_state_rounding']['default']:.3g}"
        " (at the defaults)",
    ]
    for s in b["state"]:
        lines.append(f"  ESO {s['name']} {s['format']}: arithmetic <= {s['arithmetic_bound']['all']:.3g}"
                     f" ({s['arithmetic_bound']['default']:.3g} default); saturation to {s['declared_box']}:"
                     f" <= {s['saturation_part']['all']:.3g}")
    o = report["overflow"]
    lines.append(f"  overflow: {'none (proved)' if o['proved'] else 'POSSIBLE'}, {o['containers_checked']} containers,"
                 f" least headroom {o['least_headroom_bits']} bits")
    if not report["ranges_consistent"]:
        lines.append("  the declared ESO box is not invariant over one step: the stored state is saturated")
    lines.append(f"  kappa_step_q on the AVR: {report['avr_step']}")
    lines.append(verdict(report))
    return "\n".join(lines)


def meets_budget(report: dict) -> bool:
    """The design's targets hold: the one-step torque bound within its budget (at the default
    tunables, or over the whole box with budget_scope "all"), the drift bound within its
    budget (where it has one), and no overflow."""
    b = report["bounds"]
    scope = "all" if report["fixed_options"]["budget_scope"] == "all" else "default"
    drift = b["u_drift_from_state_rounding"]
    drift_ok = report["fixed_options"]["drift_budget_fraction"] is None or drift["default"] <= drift["budget"]
    return b["u"][scope] <= b["u_budget"] and drift_ok and report["overflow"]["proved"]


def verdict(report: dict) -> str:
    """One line: the proven torque bound against its budget, and whether the design meets it."""
    b = report["bounds"]
    scope = "all" if report["fixed_options"]["budget_scope"] == "all" else "default"
    where = "over the whole tunable range" if scope == "all" else "at the default tunables"
    drift = b["u_drift_from_state_rounding"]
    parts = [f"|u - u_real| <= {b['u'][scope]:.3g} N m {where} against a budget of {b['u_budget']:.3g} N m"]
    if report["fixed_options"]["drift_budget_fraction"] is not None:
        parts.append(f"drift {drift['default']:.3g} against {drift['budget']:.3g}")
    if not report["overflow"]["proved"]:
        parts.append("overflow NOT proved")
    return f"verdict: {', '.join(parts)}: {'meets' if meets_budget(report) else 'does not meet'}"


class FixedBackend:
    """The fixed-point back end as a `codegen.backends.Backend` (numeric "fixed").

    fixed : the design's FixedOptions (default FixedOptions()). Its files sit beside the float
    back end's kappa_config.h (the parameter ids, defaults and ranges both share), which it
    writes where missing; the firmware build reads both back ends' files.
    """

    numeric = "fixed"
    description = ("fixed point with a proven error bound (kappa_controller_fixed.{h,c} and kappa_fixed.json,"
                   " beside the float files)")
    run_label = "fixed point"
    code_label = "fixed-point C"

    def __init__(self, fixed: FixedOptions | None = None) -> None:
        self.fixed = fixed

    @property
    def firmware_file_names(self) -> tuple[str, ...]:
        return (*backends.get("float").firmware_file_names, *FILES)

    def build(self, spec: PlantSpec, options: ControllerOptions | None = None) -> FixedBuild:
        """The design and its files (cached_build: once per inputs)."""
        return cached_build(spec, options, self.fixed)

    def render(self, spec: PlantSpec, options: ControllerOptions) -> Rendering:
        build = self.build(spec, options)
        config = {"kappa_config.h": backends.get("float").render(spec, options).files["kappa_config.h"]}
        report = build.report
        brief = {"bounds": report["bounds"], "meets_budget": meets_budget(report), "verdict": verdict(report),
                 "design_from_cache": build.cached_from is not None}
        notes = () if build.cached_from is None else (f"fixed-point design read from the cache ({build.cached_from})",)
        return Rendering(self.numeric, dict(build.files), report, self.summary(spec, options), shared=config,
                         brief=brief, notes=notes)

    def summary(self, spec: PlantSpec, options: ControllerOptions) -> tuple[str, ...]:
        """The proven bound, ending with the verdict line (`format_report`)."""
        return tuple(format_report(self.build(spec, options).report).splitlines())

    def progress(self):
        """The design's bar (codegen.fixed.progress.terminal_bar)."""
        return progress.terminal_bar()

    def firmware_files(self, spec: PlantSpec, options: ControllerOptions) -> dict[str, str]:
        return {**backends.get("float").firmware_files(spec, options), **self.build(spec, options).files}

    def host_library(self, spec: PlantSpec, options: ControllerOptions) -> HostLibrary:
        return host_library(self.build(spec, options))


def host_sources(build: FixedBuild) -> dict[str, str]:
    """The files the host (SIL) library of `build` is compiled from: the generated C, the float
    back end's kappa_config.h and the host shim (fixed_host.j2)."""
    design = build.design
    files = {k: v for k, v in build.files.items() if k.endswith((".c", ".h"))}
    files["kappa_config.h"] = backends.get("float").render(design.spec, design.options).files["kappa_config.h"]
    files["kappa_fixed_host.c"] = templating.environment().get_template("fixed_host.j2").render(
        derived=build.context["derived"], state=build.context["state"], signals=build.context["signal_names"],
        derived_count=build.context["derived_count"])
    return files


def host_library(build: FixedBuild) -> HostLibrary:
    return HostLibrary(host_sources(build), ("kappa_controller_fixed.c", "kappa_fixed_host.c"), "libkappa_fixed.so",
                       "sil_fixed", build.design.spec.name)
