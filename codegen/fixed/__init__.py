"""Fixed-point back end: range analysis, formats, a proven error bound, C and a bit-exact model.

    from kappa.codegen.fixed.backend import generate_fixed, format_report
    report = generate_fixed(spec, options, "firmware/generated")   # + kappa_fixed.json
    print(format_report(report))

Modules, in pipeline order:

- `ranges`: sound interval arithmetic over an `sx_ops.OpList`, vectorised over boxes, with
  subdivision (tunable partition, bisection); refuses unbounded ranges and divisors or function
  arguments whose range touches a pole, naming the node.
- `formats`: Q formats (int16/int32 containers, fraction length from the proven range) and the
  AVR cost model.
- `program`: the op list lowered to integer operations (the semantics every consumer shares).
- `error_bound`: rounding-error intervals of every node over boxes (float32 setter included),
  the saturation split of the stored ESO state, and the no-overflow proof.
- `design`: the whole analysis for a spec and options, and the word-length search.
- `int_model`: bit-exact numpy model of the generated arithmetic.
- `fixed_c`, `primitives`: the C of the step (with AVR inline-assembly products and shifts).
- `backend`: templates fixed_header.j2 / fixed_source.j2, the report (kappa_fixed.json) and its
  verdict line, the host library's sources, and `FixedBackend`, this back end in the table of
  codegen.backends; `cached_build` remembers builds in the process and on disk (`cache`: keyed by
  every input and the generator's sources, safe under concurrent processes).
- `progress`: the design's stages for a progress bar (`terminal_bar`, shown past one second).
(The host side of fixed point, its SIL library and its AVR bench, is in kappa.host: sil, bench_avr,
bench_cases, the same modules as the float back end's.)
"""
