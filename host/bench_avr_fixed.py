"""Cycles of the fixed-point step on the emulated ATmega328P, and its results on the target.

`fixed_benchmark(spec, options)` builds firmware/bench_fixed (avr-gcc -Os) against the
generated kappa_controller_fixed.c, runs it in simavr (`host.emulator.run_cycles`) and returns

- `step_cycles`: kappa_step_q (ESO update + law + clamp, integer inputs and outputs) per
  recorded sample, marker to marker minus the empty-interval overhead; `float_api_cycles`: the
  same for kappa_step (float inputs converted once, outputs converted back);
- `set_cycles`: one kappa_param_set (derived constants in float + quantisation);
- `step_profile`: where the step's cycles go (markers after its entry and each store);
- the same step designed for a 20 times looser torque budget (`_at_a_loose_budget`): what
  format choices alone can buy;
- `derived`: the constants the AVR's own float setter quantised, and `mismatches`: the number of
  integer results (8 per case) of the AVR that differ from codegen.fixed.int_model run on the
  same integer inputs and the AVR's derived constants: recorded samples in sequence, then
  random check cases over the whole box.

The recorded inputs are those of the float bench (host.bench_avr.recorded_inputs), rounded to
the Q formats exactly as kappa_step does. Builds are cached by content under build/bench_fixed/.
"""

from __future__ import annotations

import math
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np

from kappa.codegen import paths
from kappa.codegen import generate as gen
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed import int_model
from kappa.codegen.fixed.avr_ir import parse
from kappa.codegen.fixed.avr_peephole import path_cycles
from kappa.codegen.fixed.backend import SIGNALS, STATE_FIELDS, saturation_box, signal_formats
from kappa.codegen.fixed.design import FixedOptions
from kappa.host.sil_fixed import cached_build, host_sources
from kappa.codegen.spec import PlantSpec

BENCH_DIR = paths.FIRMWARE_DIR / "bench_fixed"
DEFAULT_BUILD_DIR = paths.build_dir("bench_fixed")
CHECKS = 300


def to_q(x: np.ndarray, frac: int, lo_q: int, hi_q: int) -> np.ndarray:
    """kappa_input_q of the C: round half away from zero, clamped to [lo_q, hi_q]."""
    v = np.asarray(x, dtype=np.float32).astype(np.float64) * 2.0**frac
    q = np.where(v >= 0, np.floor(v + 0.5), -np.floor(-v + 0.5))
    return np.clip(q, lo_q, hi_q).astype(np.int64)


def _c_row(values) -> str:
    return "{" + ", ".join(str(int(v)) for v in values) + "}"


def _c_float(x: float) -> str:
    from kappa.codegen.float_c import c_float

    return c_float(float(x))


def check_cases(build, n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Random integer states (n, 3) in the ESO box and q inputs (n, 5) in their ranges."""
    design = build.design
    program = design.chosen.program
    rng = np.random.default_rng(seed)
    states = np.zeros((n, 3), dtype=np.int64)
    for e, f in enumerate(program.state_formats):
        lo, hi = design.state_ranges[e]
        states[:, e] = rng.integers(math.ceil(lo * 2.0**f.f), math.floor(hi * 2.0**f.f) + 1, n)
    sig = {s["name"]: s for s in build.context["signals"]}
    inputs = np.zeros((n, 5), dtype=np.int64)
    for j, name in enumerate(SIGNALS):
        inputs[:, j] = rng.integers(sig[name]["lo_q"], sig[name]["hi_q"] + 1, n)
    # corners of the box among them
    corners = min(n // 4, 64)
    for c in range(corners):
        for e in range(3):
            lo, hi = design.state_ranges[e]
            f = program.state_formats[e]
            states[c, e] = math.ceil(lo * 2.0**f.f) if (c >> e) & 1 else math.floor(hi * 2.0**f.f)
        for j, name in enumerate(SIGNALS):
            inputs[c, j] = sig[name]["lo_q"] if (c >> (3 + j % 3)) & 1 else sig[name]["hi_q"]
    return states, inputs


#: random cases per parameter set drawn on the target (bench_fixed.c `random_cases`)
RANDOM_CASES = 1500
SEED = 2463534242  # bench_fixed.c's bench_seed
SET_TUNABLES = ("prediction_time", "observer_eps", "torque_limit", "control_weight", "sample_time")


def parameter_sets(spec: PlantSpec) -> list[list[tuple[int, float]]]:
    """(id, value) of each parameter set the random cases run with: a middle point with a
    control weight (kappa_w < 1: the product the defaults bypass), the corner of the smallest
    horizon, eps and sample time with the largest weight, then the defaults again."""
    ids = [t.name for t in spec.tunables]
    sets = []
    for where in ("middle", "corner", "default"):
        row = []
        for name in SET_TUNABLES:
            t = spec.tunable(name)
            value = {"middle": t.min + 0.35 * (t.max - t.min),
                     "corner": t.max if name == "control_weight" else t.min + 0.02 * (t.max - t.min),
                     "default": t.default}[where]
            row.append((ids.index(name), float(np.float32(value))))
        sets.append(row)
    return sets


def random_boxes(build) -> tuple[list[int], list[int]]:
    """[lo], [hi] of the 3 states and 5 q inputs the random cases are drawn from."""
    design = build.design
    program = design.chosen.program
    lo, hi = [], []
    for e, f in enumerate(program.state_formats):
        a, b = design.state_ranges[e]
        lo.append(math.ceil(a * 2.0**f.f))
        hi.append(math.floor(b * 2.0**f.f))
    sig = {s["name"]: s for s in build.context["signals"]}
    lo += [sig[n]["lo_q"] for n in SIGNALS]
    hi += [sig[n]["hi_q"] for n in SIGNALS]
    return lo, hi


def random_draws(build, n_sets: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The states (n_sets * n, 3) and q inputs (n_sets * n, 5) bench_draw gives on the target."""
    lo, hi = random_boxes(build)
    seed = SEED
    out = np.zeros((n_sets * n, 8), dtype=np.int64)
    m32 = 0xFFFFFFFF
    for c in range(n_sets * n):
        for j in range(8):
            span = (hi[j] - lo[j]) & m32
            mask = (1 << span.bit_length()) - 1
            while True:
                seed ^= (seed << 13) & m32
                seed ^= seed >> 17
                seed ^= (seed << 5) & m32
                r = seed & mask
                if r <= span:
                    break
            v = (lo[j] + r) & m32
            out[c, j] = v - (1 << 32) if v >= 1 << 31 else v
    return out[:, :3], out[:, 3:]


def data_header(build, inputs_f: np.ndarray, states: np.ndarray, inputs_q_check: np.ndarray) -> str:
    design = build.design
    ctx = build.context
    sig = {s["name"]: s for s in ctx["signals"]}
    sfmt = signal_formats(design, design.chosen.program)
    q_rows = np.stack([to_q(inputs_f[:, j], sfmt[n].f, sig[n]["lo_q"], sig[n]["hi_q"])
                       for j, n in enumerate(SIGNALS)], axis=1)
    names = design.controller.derived_names
    spec = design.spec
    set_id = [t.name for t in spec.tunables].index("observer_eps")
    t = spec.tunable("observer_eps")
    set_value = 0.5 * (t.default + t.max)
    sets = parameter_sets(spec)
    lo, hi = random_boxes(build)
    lines = [
        "/* bench_fixed_data.h: generated by host/bench_avr_fixed.py; recorded inputs and check cases */",
        "#include <avr/pgmspace.h>",
        f"#define BENCH_SAMPLES {len(inputs_f)}",
        f"#define BENCH_CHECKS {len(states)}",
        f"#define BENCH_DERIVED_COUNT {len(names)}",
        f"#define BENCH_Y0 {_c_float(inputs_f[0, 0])}",
        f"#define BENCH_SET_ID {set_id}",
        f"#define BENCH_SET_VALUE {_c_float(set_value)}",
        "#define BENCH_DERIVED_GET(d, x) do { " + " ".join(f"(d)[{e}] = (int32_t)(x).{n};" for e, n in enumerate(names))
        + " } while (0)",
        "#define BENCH_STATE_GET(s, x) do { " + " ".join(f"(s)[{e}] = (int32_t)(x).{f};" for e, f in enumerate(STATE_FIELDS))
        + " } while (0)",
        "#define BENCH_STATE_PUT(x, s) do { " + " ".join(
            f"(x).{f} = ({ctx['state'][e]['ctype']})(s)[{e}];" for e, f in enumerate(STATE_FIELDS)) + " } while (0)",
        "static const kappa_input_q_t bench_inputs_q[BENCH_SAMPLES] PROGMEM = {",
        *[f"    {_c_row(r)}," for r in q_rows],
        "};",
        "static const kappa_input_t bench_inputs_f[BENCH_SAMPLES] PROGMEM = {",
        *["    {" + ", ".join(_c_float(v) for v in r) + "}," for r in inputs_f],
        "};",
        "static const int32_t bench_check_state[BENCH_CHECKS][3] PROGMEM = {",
        *[f"    {{{', '.join(f'{int(v)}L' for v in r)}}}," for r in states],
        "};",
        "static const kappa_input_q_t bench_check_inputs[BENCH_CHECKS] PROGMEM = {",
        *[f"    {_c_row(r)}," for r in inputs_q_check],
        "};",
        f"#define BENCH_RANDOM {RANDOM_CASES}",
        f"#define BENCH_RANDOM_SETS {len(sets)}",
        f"#define BENCH_SET_SIZE {len(sets[0])}",
        "typedef struct { uint8_t id; float value; } bench_set_t;",
        "static const bench_set_t bench_sets[BENCH_RANDOM_SETS][BENCH_SET_SIZE] = {",
        *["    {" + ", ".join(f"{{{i}, {_c_float(v)}}}" for i, v in row) + "}," for row in sets],
        "};",
        "static const int32_t bench_random_lo[8] = {" + ", ".join(f"{v}L" for v in lo) + "};",
        "static const int32_t bench_random_hi[8] = {" + ", ".join(f"{v}L" for v in hi) + "};",
    ]
    return "\n".join(lines) + "\n", q_rows


def _make(work: Path) -> None:
    import subprocess

    from kappa.host.emulator import EmulatorError

    cmd = ["make", "-s", "-C", str(BENCH_DIR), f"BUILD={work}", f"GEN={work / 'gen'}", f"DATA={work / 'gen'}",
           f"{work}/bench_fixed.elf"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise EmulatorError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")


def _int32s(data: list[tuple[int, int, int]], reg: int) -> list[int]:
    raw = bytes(v for _, v, r in data if r == reg)
    return list(struct.unpack(f"<{len(raw) // 4}i", raw[: len(raw) // 4 * 4]))


def model_outputs(build, states: np.ndarray, inputs_q: np.ndarray, derived: np.ndarray) -> np.ndarray:
    """int_model results (N, 8) as the bench writes them: u, u_unc, xh1-3, next state x1-3."""
    design = build.design
    program = design.chosen.program
    n = len(states)
    feed = {}
    for e in range(3):
        feed[(design.port["state"], e)] = states[:, e]
    for j, name in enumerate(SIGNALS):
        feed[(design.port[name], 0)] = inputs_q[:, j]
    for e in range(len(design.controller.derived_names)):
        feed[(design.port["derived"], e)] = np.full(n, int(derived[e]), dtype=np.int64)
    outs, _ = int_model.run(program, {k: v for k, v in feed.items() if k in program.input_formats})
    ou = design.out_port
    cols = [(ou["u"], 0), (ou["u_unc"], 0)] + [(ou["estimate"], e) for e in range(3)] + \
           [(ou["state_next"], e) for e in range(3)]
    return np.stack([outs[c] for c in cols], axis=1)


def model_sequence(build, y0_state: np.ndarray, inputs_q: np.ndarray, derived: np.ndarray) -> np.ndarray:
    rows = []
    state = np.asarray(y0_state, dtype=np.int64).reshape(1, 3)
    for q in inputs_q:
        r = model_outputs(build, state, q.reshape(1, 5), derived)[0]
        rows.append(r)
        state = r[5:8].reshape(1, 3)
    return np.array(rows)


def _bench_files(build, checks: int) -> tuple[dict[str, str], dict]:
    """The bench firmware's generated files (the step, config and recorded data) and the data:
    the float bench's recorded inputs and `checks` random cases over the whole box."""
    from kappa.host.bench_avr import recorded_inputs

    inputs_f = recorded_inputs(build.design.spec, build.design.options)
    states, inputs_q_check = check_cases(build, checks)
    header, q_rows = data_header(build, np.asarray(inputs_f, dtype=np.float32), states, inputs_q_check)
    files = {k: v for k, v in host_sources(build).items() if k != "kappa_fixed_host.c"}
    files["bench_fixed_data.h"] = header
    return files, {"inputs_f": inputs_f, "states": states, "inputs_q_check": inputs_q_check, "q_rows": q_rows}


def _built_elf(spec: PlantSpec, files: dict[str, str], build_dir: Path | None) -> Path:
    """bench_fixed.elf for these generated files, built once per content."""
    key = gen.content_hash(files, [(BENCH_DIR / src).read_text() for src in ("bench_fixed.c", "Makefile")])
    root = Path(build_dir) if build_dir else DEFAULT_BUILD_DIR
    work = root / f"{spec.name}-{key[:16]}"
    elf = work / "bench_fixed.elf"
    if not elf.exists():
        (work / "gen").mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            (work / "gen" / name).write_text(text)
        _make(work)
    return elf


#: first GPIOR0 value of the section markers `step_profile` adds (bench_fixed.c uses 1-9)
PROFILE_MARK_BASE = 20


def instrument_step(source: str, build=None) -> tuple[str, list[str]]:
    """kappa_step_q with a GPIOR0 marker after its entry and after every store to an output or
    to the stored state; returns the source and each section's label. The assembly step (if
    the file has one) is generated again with its markers; otherwise the C step gets them."""
    head = '__asm__ (\n    "    .pushsection .text.kappa_step_q'
    if build is not None and head in source:
        from kappa.codegen.fixed.backend import assembly_step, derived_formats, step_layout

        design = build.design
        program = design.chosen.program
        step, _ = assembly_step(design, step_layout(design, program, derived_formats(design, program)),
                                marker=PROFILE_MARK_BASE)
        start = source.index("\n", source.index(head) + len("__asm__ (\n")) + 1
        end = source.index('    "    .popsection', start)
        source = source[:start] + "".join(f"    {line}\n" for line in step.c_strings()) + source[end:]
        return source, ["call and entry"] + [f"until {x}" for x in step.stores] + ["return"]
    start = source.index("int16_t kappa_step_q(")
    open_brace = source.index("{\n", start) + 2
    end = source.index("\n}\n", open_brace)
    lines = source[open_brace:end].split("\n")
    labels = ["call and entry"]
    body = [f"    GPIOR0 = {PROFILE_MARK_BASE};"]
    for line in lines:
        body.append(line)
        text = line.strip()
        if text.startswith(("q->out.", "q->s.")) and "=" in text:
            body.append(f"    GPIOR0 = {PROFILE_MARK_BASE + len(labels)};")
            labels.append(f"until {text.split('=')[0].strip()}")
    labels.append("return")
    out = source[:open_brace] + "\n".join(body) + source[end:]
    return out.replace('#include "kappa_controller_fixed.h"', '#include "kappa_controller_fixed.h"\n#include <avr/io.h>', 1), labels


def step_profile(spec: PlantSpec, options: ControllerOptions | None = None, fixed: FixedOptions | None = None,
                 build_dir: Path | None = None) -> list[dict]:
    """Where kappa_step_q's cycles go: mean cycles per section over the recorded samples.

    A diagnostic: a marker is an LDI and an OUT (one cycle of it subtracted per section) and
    pins the order of the code around it, so the sections add up to a little more than the
    step's mean (about 2.5 % for the lever arm).
    """
    from kappa.host import emulator

    build = cached_build(spec, options, fixed)
    files, bench = _bench_files(build, 8)
    q_rows = bench["q_rows"]
    files["kappa_controller_fixed.c"], labels = instrument_step(files["kappa_controller_fixed.c"], build)
    elf = _built_elf(spec, files, build_dir)
    run = emulator.run_cycles(elf, max_cycles=200_000_000, timeout_s=120.0, exit_on_marker=9)
    sections = np.zeros(len(labels))
    samples, previous = 0, None
    for cycle, value in run.markers:
        if value == 3:
            previous = cycle
        elif previous is not None and (value == 4 or value >= PROFILE_MARK_BASE):
            index = len(labels) - 1 if value == 4 else value - PROFILE_MARK_BASE
            sections[index] += cycle - previous - 1
            previous = None if value == 4 else cycle
            samples += value == 4
            if samples >= len(q_rows):
                break
    return [{"section": label, "cycles": round(float(c) / max(samples, 1), 1)} for label, c in zip(labels, sections)]


def fixed_benchmark(spec: PlantSpec, options: ControllerOptions | None = None, fixed: FixedOptions | None = None,
                    checks: int = CHECKS, build_dir: Path | None = None, c_step: bool = False) -> dict:
    """Build, run in simavr, check against the model; see the module docstring.

    c_step : compile the generated C step even where the file has the assembly one
        (-DKAPPA_STEP_C), to measure the two side by side.
    """
    from kappa.host import emulator

    build = cached_build(spec, options, fixed)
    files, bench = _bench_files(build, checks)
    if c_step:
        files["kappa_controller_fixed.c"] = ("#define KAPPA_STEP_C 1   /* the C step, for comparison */\n"
                                             + files["kappa_controller_fixed.c"])
    inputs_f, states, inputs_q_check, q_rows = (bench[k] for k in ("inputs_f", "states", "inputs_q_check", "q_rows"))
    elf = _built_elf(spec, files, build_dir)
    run = emulator.run_cycles(elf, max_cycles=200_000_000, timeout_s=120.0, exit_on_marker=9)
    cal = run.delta(1, 2)
    step, float_api = [], []
    after = -1
    for _ in range(len(q_rows)):
        c3 = run.cycle_of(3, after)
        c4 = run.cycle_of(4, c3)
        c5 = run.cycle_of(5, c4)
        c6 = run.cycle_of(6, c5)
        step.append(c4 - c3 - cal)
        float_api.append(c6 - c5 - cal)
        after = c6
    set_cycles = run.delta(7, 8) - cal
    words = _int32s(run.data, 1)
    n_d = len(build.design.controller.derived_names)
    derived = np.array(words[:n_d], dtype=np.int64)
    fixed_part = 8 * (len(q_rows) + len(states))
    body = np.array(words[n_d:n_d + fixed_part], dtype=np.int64).reshape(-1, 8)
    seq_avr, check_avr = body[: len(q_rows)], body[len(q_rows):]
    n_sets = len(parameter_sets(spec))
    rand_states, rand_inputs = random_draws(build, n_sets, RANDOM_CASES)
    at = n_d + fixed_part
    random_mismatches, random_values = 0, 0
    for k in range(n_sets):
        set_derived = np.array(words[at:at + n_d], dtype=np.int64)
        at += n_d
        got = np.array(words[at:at + 8 * RANDOM_CASES], dtype=np.int64).reshape(-1, 8)
        at += 8 * RANDOM_CASES
        rows = slice(k * RANDOM_CASES, (k + 1) * RANDOM_CASES)
        want = model_outputs(build, rand_states[rows], rand_inputs[rows], set_derived)
        random_mismatches += int(np.sum(got != want))
        random_values += int(got.size)
    # the model from the same initial state (kappa_state_init on the AVR = quantised y0)
    init = build.design.controller.initial_state(float(np.float32(inputs_f[0][0])))
    program = build.design.chosen.program
    y0_state = []
    for e, f in enumerate(program.state_formats):
        lo_q, hi_q = saturation_box(build.design, program, e)
        v = float(np.float32(init[e])) * 2.0**f.f
        q = math.floor(v + 0.5) if v >= 0 else -math.floor(-v + 0.5)
        y0_state.append(min(max(q, lo_q), hi_q))
    seq_model = model_sequence(build, np.array(y0_state), q_rows, derived)
    check_model = model_outputs(build, states, inputs_q_check, derived)
    mismatches = int(np.sum(seq_avr != seq_model) + np.sum(check_avr != check_model))
    timer = [t for t in _uint16s(run.data)]
    return {
        "elf": str(elf),
        "step_cycles": step,
        "float_api_cycles": float_api,
        "set_cycles": set_cycles,
        "derived": derived.tolist(),
        "mismatches": mismatches + random_mismatches,
        "compared_values": int(seq_avr.size + check_avr.size) + random_values,
        "random_cases": n_sets * RANDOM_CASES,
        "timer_cycles": timer[1:],
        "timer_calibration": timer[0] if timer else None,
        "flash": _flash(elf),
    }


def _uint16s(data) -> list[int]:
    raw = bytes(v for _, v, r in data if r == 2)
    return list(struct.unpack(f"<{len(raw) // 2}H", raw[: len(raw) // 2 * 2]))


def _flash(elf: Path) -> dict:
    import subprocess

    proc = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True)
    out = {}
    for line in proc.stdout.splitlines():
        f = line.split()
        if len(f) >= 2 and f[0] in (".text", ".data", ".bss") and f[1].isdigit():
            out[f[0]] = int(f[1])
    return out


def step_path_cycles(build) -> list[int] | None:
    """[shortest, longest] cycles of kappa_step_q's own instructions (entry to RET, the call
    not included) at the default tunables (kappa_w = 1: its product skipped), by the
    datasheet (avr_peephole.path_cycles); None for the C step. Every path, also those the
    recorded inputs do not take (all three ESO states saturating in one step). The lines are
    read back into instructions (avr_ir.parse, which knows the unit factor's branch)."""
    lines = build.context["step_asm_lines"]
    return list(path_cycles(parse(lines), assume_one=True)) if lines else None


#: the issue's targets for the fixed step on the AVR (default configuration)
TARGET_STEP_CYCLES = 600
TARGET_STRETCH_CYCLES = 400
TARGET_FRACTION_OF_FLOAT = 0.25


def _without_innovation_limit(spec: PlantSpec, options: ControllerOptions, fixed: FixedOptions | None) -> dict:
    """The same design for the paper's ESO (no innovation limit): its innovation spans the whole
    position box (+-2 pi rad for the lever arm), which is what costs the 32-bit products."""
    if options.innovation_limit is None:
        return {}
    paper = replace(options, innovation_limit=None)
    r = fixed_benchmark(spec, paper, fixed, checks=8)
    bounds = cached_build(spec, paper, fixed).report["bounds"]
    return {"fixed_step_cycles_without_innovation_limit": max(r["step_cycles"]),
            "fixed_u_bound_default_without_innovation_limit": bounds["u"]["default"]}


#: how much looser than the design's own the torque budget of `_at_a_loose_budget` is
LOOSE_BUDGET_FACTOR = 20


def _at_a_loose_budget(spec: PlantSpec, options: ControllerOptions, fixed: FixedOptions | None) -> dict:
    """What the formats alone can buy: the same step designed for a torque budget
    LOOSE_BUDGET_FACTOR (20) times the design's, with no drift and no range budget (a bound no user would want, about 14 % of the
    torque limit for the lever arm). Its cycles are the floor of this program on this back end:
    what is left is the products, loads, stores, clamps and saved registers of the step itself."""
    base = fixed or FixedOptions()
    loose = replace(base, u_budget_fraction=LOOSE_BUDGET_FACTOR * base.u_budget_fraction,
                    drift_budget_fraction=None, range_budget_fraction=None)
    r = fixed_benchmark(spec, options, loose, checks=8)
    bounds = cached_build(spec, options, loose).report["bounds"]
    return {"fixed_step_cycles_at_loose_budget": max(r["step_cycles"]),
            "fixed_u_bound_default_at_loose_budget": bounds["u"]["default"],
            "fixed_loose_budget_mismatches": r["mismatches"]}


def bench_section(spec: PlantSpec, options: ControllerOptions | None = None, fixed: FixedOptions | None = None,
                  float_cycles: int | None = None) -> dict:
    """The fixed-point entries of `kappa bench`'s "avr" section (keys prefixed fixed_).

    float_cycles : the float step's max cycles on the same recorded inputs (measured here with
        host.bench_avr when not given).
    """
    from kappa.host import bench_avr

    options = (options or ControllerOptions()).validate()
    r = fixed_benchmark(spec, options, fixed)
    if float_cycles is None:
        float_cycles = bench_avr.bench(spec, options, "kappa", None, bench_avr.recorded_inputs(spec, options)).max_cycles
    build = cached_build(spec, options, fixed)
    sizes = bench_avr.symbol_sizes(Path(r["elf"]))
    step = max(r["step_cycles"])
    bounds = build.report["bounds"]
    c_step = fixed_benchmark(spec, options, fixed, c_step=True)   # avr-gcc's code, same inputs
    return {
        "fixed_step_cycles": step,
        "fixed_avr_step": build.report["avr_step"],
        "fixed_step_cycles_c_step": max(c_step["step_cycles"]),
        "fixed_asm_to_c_step": round(step / max(c_step["step_cycles"]), 4),
        "fixed_c_step_vs_model_mismatches": c_step["mismatches"],
        "fixed_step_cycles_mean": round(float(np.mean(r["step_cycles"])), 1),
        "fixed_step_cycles_min": min(r["step_cycles"]),
        "fixed_step_path_cycles": step_path_cycles(build),
        "fixed_float_api_step_cycles": max(r["float_api_cycles"]),
        "fixed_param_set_cycles": r["set_cycles"],
        "fixed_to_float": round(step / float_cycles, 4),
        "fixed_step_flash_bytes": sizes.get("kappa_step_q", 0),
        "fixed_avr_vs_model_mismatches": r["mismatches"],
        "fixed_avr_values_compared": r["compared_values"],
        "fixed_u_bound": bounds["u"]["all"],
        "fixed_u_bound_default": bounds["u"]["default"],
        "fixed_u_bound_float_api": bounds["u_float_api"]["all"],
        "fixed_u_drift_bound_default": bounds["u_drift_from_state_rounding"]["default"],
        "fixed_step_sections": step_profile(spec, options, fixed),
        **_without_innovation_limit(spec, options, fixed),
        **_at_a_loose_budget(spec, options, fixed),
        "fixed_targets": {
            "fixed_step_cycles_max": TARGET_STEP_CYCLES,
            "fixed_step_cycles_stretch": TARGET_STRETCH_CYCLES,
            "fixed_to_float_max": TARGET_FRACTION_OF_FLOAT,
            "fixed_step_cycles_met": step <= TARGET_STEP_CYCLES,
            "fixed_to_float_met": step <= TARGET_FRACTION_OF_FLOAT * float_cycles,
        },
    }
