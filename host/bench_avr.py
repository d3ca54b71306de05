"""Exact cycle counts of the controller step on an emulated ATmega328P (simavr, 16 MHz), and its
results on the target, for both numerics.

Each bench firmware is built with avr-gcc -Os against the generated C (cached by content under
build/bench/ and build/bench_fixed/), run in the simavr harness (`host.emulator.run_cycles`),
and read back from its GPIOR0 cycle markers, Timer1 counts (GPIOR2) and results (GPIOR1):

- firmware/bench (`bench`): the generated float C (`kappa`), or casadi's own CodeGenerator
  output (`casadi_real=float`, `casadi_int=int`) of the same Functions: the step with the derived
  constants computed inside it (`casadi`, the controller as one casadi Function: the baseline of
  the 60 % target), or the same derived/step split as ours (`casadi-split`). Step cycles are
  (end marker - begin marker) - (the same for an empty interval), per recorded sample: the call
  of the step with its argument set-up, nothing else. Timer1 gives the same numbers from inside
  the firmware (up to a constant offset, see `BenchRun.timer_agrees`).
- firmware/bench_fixed (`fixed_benchmark`): kappa_step_q (integer inputs and outputs) and
  kappa_step (the float API) per recorded sample, one kappa_param_set, and the integer results
  of recorded, check and random cases, compared with codegen.fixed.int_model (`mismatches`);
  `step_profile` says where the step's cycles go.

- streamed benches (`stream_elf` + `stream_float`, `fixed_stream_elf` + `stream_fixed`): the same
  steps on any number of (state, inputs) cases the harness feeds through GPIOR1 reads (--input),
  each stepped from its own state: the closed loops of the experiments and the worst-case
  search (host.bench_search) run on these.

The inputs and cases are host.bench_cases; the sections of `kappa bench`, host.bench_report.
"""

from __future__ import annotations

import math
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from kappa.codegen import backends, paths
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed.avr_ir import parse
from kappa.codegen.fixed.avr_peephole import path_cycles
from kappa.codegen.fixed.backend import cached_build, host_sources, saturation_box
from kappa.codegen.fixed.design import FixedOptions
from kappa.codegen.generate import emitted_functions
from kappa.codegen.spec import PlantSpec
from kappa.codegen.sx_ops import without_names
from kappa.host.bench_cases import (CHECKS, RANDOM_CASES, SIGNALS, data_header, check_cases, inputs_header,
                                    model_outputs, model_sequence, parameter_sets, random_draws, recorded_inputs, to_q)

BENCH_DIR = paths.FIRMWARE_DIR / "bench"
FIXED_BENCH_DIR = paths.FIRMWARE_DIR / "bench_fixed"
DEFAULT_BUILD_DIR = paths.build_dir("bench")
FIXED_BUILD_DIR = paths.build_dir("bench_fixed")
MARK_CAL = (1, 2)
MARK_STEP = (3, 4)
MARK_KAPPA = (5, 6)
MARK_DONE = 7
#: kappa: the generated float C; casadi: casadi's CodeGenerator output of the step with the
#: derived constants computed inside it; casadi-split: casadi's output of the same split
IMPLEMENTATIONS = ("kappa", "casadi", "casadi-split")


@dataclass
class BenchRun:
    """Cycle counts of one bench firmware run (one entry per recorded sample)."""

    implementation: str
    options: ControllerOptions
    step_cycles: list[int]
    kappa_cycles: list[int]
    timer_cycles: list[int]
    results: np.ndarray  # (samples, 5): u, u_unc, xh after the step
    flash: dict[str, int] = field(default_factory=dict)
    elf: Path | None = None

    @property
    def max_cycles(self) -> int:
        return max(self.step_cycles)

    @property
    def mean_cycles(self) -> float:
        return float(np.mean(self.step_cycles))

    @property
    def timer_offsets(self) -> set[int]:
        """Timer1 count minus marker count, per sample (calibrated the same way)."""
        return {t - c for t, c in zip(self.timer_cycles, self.step_cycles)}

    @property
    def timer_agrees(self) -> bool:
        """Timer1 inside the firmware measures every step as the markers do, up to one fixed offset.

        The calibration pair in main reads TCNT1 with `lds`, the adapter with `ld`/`ldd`, which
        sample the counter at a different cycle of the instruction: a constant offset (1 cycle
        with avr-gcc 5.4), not necessarily zero.
        """
        return len(self.timer_offsets) == 1 and len(self.timer_cycles) == len(self.step_cycles)

    @property
    def timer_offset(self) -> int | None:
        return next(iter(self.timer_offsets)) if self.timer_agrees else None

    def summary(self) -> dict:
        out = {"max": self.max_cycles, "mean": round(self.mean_cycles, 1), "min": min(self.step_cycles)}
        if self.kappa_cycles:
            out["kappa_max"] = max(self.kappa_cycles)
        return out


# --------------------------------------------------------------------------- the float bench
def casadi_functions(spec: PlantSpec, options: ControllerOptions | None = None,
                     composed: bool = True) -> list[ca.Function]:
    """The Functions handed to casadi's CodeGenerator, with casadi's default options.

    composed: kappa_casadi_step(state, y, gyro, r, rd, rdd, tunables) = step(..., derived(tunables)),
    the controller as one casadi Function (the derived constants are recomputed every call);
    otherwise the same split as the float back end: kappa_casadi_derived(tunables) and
    kappa_casadi_step(state, y, gyro, r, rd, rdd, derived). The step has the float C's outputs
    (controller.step without kappa).
    """
    fns = emitted_functions(spec, options)
    derived = _casadi_copy("kappa_casadi_derived", fns.derived)
    step = without_names(fns.step)   # casadi's code computes the step's outputs only
    if not composed:
        return [derived, _casadi_copy("kappa_casadi_step", step)]
    syms = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in() - 1)]
    tunables = ca.SX.sym("tunables", fns.derived.sparsity_in(0))
    outs = step.call(syms + [fns.derived.call([tunables])[0]])
    names = [step.name_in(i) for i in range(step.n_in() - 1)] + ["tunables"]
    return [derived, ca.Function("kappa_casadi_step", syms + [tunables], outs, names, step.name_out())]


def casadi_sources(spec: PlantSpec, options: ControllerOptions | None = None, composed: bool = True) -> dict[str, str]:
    """kappa_casadi.{c,h}: casadi's CodeGenerator output (casadi_real=float, casadi_int=int)."""
    cg = ca.CodeGenerator("kappa_casadi.c", {"casadi_real": "float", "casadi_int": "int", "with_header": True})
    for fn in casadi_functions(spec, options, composed):
        cg.add(fn)
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + "/")
        return {n: (Path(tmp) / n).read_text() for n in ("kappa_casadi.c", "kappa_casadi.h")}


def _casadi_copy(name: str, fn: ca.Function) -> ca.Function:
    """`fn` rebuilt under `name` with casadi's default options (work-slot reuse on)."""
    syms = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    return ca.Function(name, syms, fn.call(syms), fn.name_in(), fn.name_out())


def casadi_sizes(spec: PlantSpec, options: ControllerOptions | None) -> dict[str, int]:
    """casadi's work sizes (arg, res, iw, w) over the Functions of both casadi benches."""
    fs = casadi_functions(spec, options, True) + casadi_functions(spec, options, False)
    return {
        "arg": max(f.sz_arg() for f in fs), "res": max(f.sz_res() for f in fs),
        "iw": max(f.sz_iw() for f in fs), "w": max(f.sz_w() for f in fs),
    }


def build_elf(spec: PlantSpec, options: ControllerOptions | None = None, implementation: str = "kappa",
              build_dir: Path | str | None = None, inputs: np.ndarray | None = None) -> Path:
    """Build (or reuse) the bench ELF for one implementation; returns its path."""
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(f"implementation {implementation!r}: choose from {IMPLEMENTATIONS}")
    options = (options or ControllerOptions()).validate()
    inputs = recorded_inputs(spec, options) if inputs is None else inputs
    return _bench_elf(spec, options, implementation, build_dir, inputs, stream=False)


def _bench_elf(spec: PlantSpec, options: ControllerOptions, implementation: str, build_dir: Path | str | None,
               inputs: np.ndarray, stream: bool) -> Path:
    """The bench firmware of one implementation: its sources written and built once per content
    hash (reused while nothing it is built from changed); `stream`: built with BENCH_STREAM=1."""
    from kappa.host import emulator

    sources = {"bench_inputs.h": inputs_header(spec, options, inputs, casadi_sizes(spec, options))}
    adapter = "kappa" if implementation == "kappa" else "casadi"
    if implementation == "kappa":
        sources.update({k: v for k, v in backends.get("float").render(spec, options).files.items()
                        if k.endswith((".c", ".h"))})
    else:
        sources.update(casadi_sources(spec, options, composed=implementation == "casadi"))
    fixed = [(BENCH_DIR / n).read_text() for n in ("Makefile", "bench.h", "bench_main.c", f"bench_{adapter}.c")]
    tag = ["stream"] if stream else []
    key = backends.content_hash(sources, fixed + [_avr_gcc_id(), *tag])[:16]
    root = Path(build_dir) if build_dir is not None else DEFAULT_BUILD_DIR
    work = root / "-".join([spec.name, options.label, implementation, *tag, key])
    elf = work / f"bench_{adapter}.elf"
    if elf.exists():
        return elf
    work.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        (work / name).write_text(text)
    composed = "1" if implementation == "casadi" else "0"
    emulator.run_make(BENCH_DIR, str(elf), f"GEN={work}", f"DATA={work}", f"CASADI={work}",
                      f"CASADI_COMPOSED={composed}", *(["BENCH_STREAM=1"] if stream else []), build_dir=work)
    return elf


def _avr_gcc_id() -> str:
    exe = shutil.which("avr-gcc")
    if exe is None:
        return "no avr-gcc"
    return subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.splitlines()[0]


def symbol_sizes(elf: Path) -> dict[str, int]:
    """Flash bytes per text symbol (avr-nm -S)."""
    out = subprocess.run(["avr-nm", "-S", "--size-sort", str(elf)], capture_output=True, text=True, check=True)
    sizes = {}
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tTwW":
            sizes[parts[3]] = int(parts[1], 16)
    return sizes


def flash_usage(elf: Path, implementation: str) -> dict[str, int]:
    sizes = symbol_sizes(elf)
    step = "kappa_step" if implementation == "kappa" else "kappa_casadi_step"
    prefix = "kappa_" if implementation == "kappa" else "kappa_casadi"
    text = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True, check=True).stdout
    sections = {p[0]: int(p[1]) for p in (line.split() for line in text.splitlines()) if len(p) >= 2 and p[1].isdigit()}
    return {
        "step_bytes": sizes.get(step, 0),
        "controller_bytes": sum(v for k, v in sizes.items() if k.startswith(prefix) or k.startswith("casadi_")),
        "elf_text_bytes": sections.get(".text", 0) + sections.get(".data", 0),
    }


def marker_intervals(markers: list[tuple[int, int]], begin: int, end: int) -> list[int]:
    """Cycles from each `begin` GPIOR0 marker to the next `end` one, in order."""
    out, start = [], None
    for cycle, value in markers:
        if value == begin:
            start = cycle
        elif value == end and start is not None:
            out.append(cycle - start)
            start = None
    return out


def run_elf(elf: Path, implementation: str, options: ControllerOptions) -> BenchRun:
    from kappa.host import emulator

    run = emulator.run_cycles(elf, max_cycles=50_000_000, timeout_s=60.0, exit_on_marker=MARK_DONE)
    if run.state not in ("done",):
        raise emulator.EmulatorError(f"bench {elf.name} ended in state {run.state}")
    (cal,) = marker_intervals(run.markers, *MARK_CAL)
    steps = [c - cal for c in marker_intervals(run.markers, *MARK_STEP)]
    kappas = [c - cal for c in marker_intervals(run.markers, *MARK_KAPPA)]
    timer_bytes = [v for _, v, reg in run.data if reg == 2]
    timer = [timer_bytes[i] | (timer_bytes[i + 1] << 8) for i in range(0, len(timer_bytes) - 1, 2)]
    timer = [t - timer[0] for t in timer[1:]]  # Timer1 count of each step minus Timer1's empty interval
    result_bytes = bytes(v for _, v, reg in run.data if reg == 1)
    values = np.array(struct.unpack(f"<{len(result_bytes) // 4}f", result_bytes), dtype=np.float32)
    return BenchRun(implementation, options, steps, kappas, timer, values.reshape(-1, 5),
                    flash_usage(elf, implementation), elf)


def bench(spec: PlantSpec, options: ControllerOptions | None = None, implementation: str = "kappa",
          build_dir: Path | str | None = None, inputs: np.ndarray | None = None) -> BenchRun:
    """Build and run one bench firmware; see module docstring."""
    options = (options or ControllerOptions()).validate()
    elf = build_elf(spec, options, implementation, build_dir, inputs)
    return run_elf(elf, implementation, options)


def option_variants() -> list[ControllerOptions]:
    """Every ESO discretisation, plain and model-assisted (velocity from the observer)."""
    from kappa.codegen import observer

    return [ControllerOptions(discretisation=d, model_assisted=m)
            for d in observer.DISCRETISATIONS for m in (False, True)]


# --------------------------------------------------------------------------- the fixed-point bench
def _make(work: Path) -> None:
    import subprocess

    from kappa.host.emulator import EmulatorError

    cmd = ["make", "-s", "-C", str(FIXED_BENCH_DIR), f"BUILD={work}", f"GEN={work / 'gen'}", f"DATA={work / 'gen'}",
           f"{work}/bench_fixed.elf"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise EmulatorError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")


def _int32s(data: list[tuple[int, int, int]], reg: int) -> list[int]:
    raw = bytes(v for _, v, r in data if r == reg)
    return list(struct.unpack(f"<{len(raw) // 4}i", raw[: len(raw) // 4 * 4]))


def _bench_files(build, checks: int) -> tuple[dict[str, str], dict]:
    """The bench firmware's generated files (the step, config and recorded data) and the data:
    the float bench's recorded inputs and `checks` random cases over the whole box."""
    inputs_f = recorded_inputs(build.design.spec, build.design.options)
    states, inputs_q_check = check_cases(build, checks)
    header, q_rows = data_header(build, np.asarray(inputs_f, dtype=np.float32), states, inputs_q_check)
    files = {k: v for k, v in host_sources(build).items() if k != "kappa_fixed_host.c"}
    files["bench_fixed_data.h"] = header
    return files, {"inputs_f": inputs_f, "states": states, "inputs_q_check": inputs_q_check, "q_rows": q_rows}


def _built_elf(spec: PlantSpec, files: dict[str, str], build_dir: Path | None) -> Path:
    """bench_fixed.elf for these generated files, built once per content."""
    key = backends.content_hash(files, [(FIXED_BENCH_DIR / src).read_text() for src in ("bench_fixed.c", "Makefile")])
    root = Path(build_dir) if build_dir else FIXED_BUILD_DIR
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
        "q_rows": np.asarray(q_rows).tolist(),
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


# --------------------------------------------------------------------------- streamed cases
#: cases per harness run of a streamed bench (its count is a uint16)
STREAM_CHUNK = 60_000


@dataclass
class StreamRun:
    """Cycles of the step on each streamed case, and what the target computed."""

    step_cycles: np.ndarray   # (N,) int64: exact cycles of each call, marker overhead removed
    results: np.ndarray       # (N, 5) float32 (float bench) or (N, 8) int64 (fixed bench)
    elf: Path


def stream_elf(spec: PlantSpec, options: ControllerOptions | None = None, implementation: str = "kappa",
               build_dir: Path | str | None = None) -> Path:
    """The float bench firmware (`implementation` as for `bench`) built with BENCH_STREAM=1:
    its cases come from the harness's --input file (firmware/bench/bench.h)."""
    options = (options or ControllerOptions()).validate()
    inputs = recorded_inputs(spec, options)[:1]
    return _bench_elf(spec, options, implementation, build_dir, inputs, stream=True)


def _stream(elf: Path, payload: bytes, count: int, step_marks: tuple[int, int], cal_marks: tuple[int, int],
            done: int, cycles_per_case: int) -> "emulator.CycleRun":
    from kappa.host import emulator

    with tempfile.NamedTemporaryFile(prefix="kappa-bench-input-", suffix=".bin") as f:
        f.write(struct.pack("<H", count) + payload)
        f.flush()
        run = emulator.run_cycles(elf, max_cycles=2_000_000 + cycles_per_case * count,
                                  timeout_s=60.0 + count / 2000, exit_on_marker=done, extra_args=["--input", f.name])
    if run.state != "done":
        raise emulator.EmulatorError(f"streamed bench {elf.name} ended in state {run.state}")
    return run


def stream_float(elf: Path, states: np.ndarray, inputs: np.ndarray) -> StreamRun:
    """Each case (ESO state (3,), inputs y, gyro, r, rd, rdd (5,)) stepped once from its own
    state on the emulated chip; exact cycles per call and the results (u, u_unc, next state)."""
    states = np.asarray(states, dtype=np.float32).reshape(-1, 3)
    inputs = np.asarray(inputs, dtype=np.float32).reshape(-1, 5)
    cycles, results = [], []
    for at in range(0, len(states), STREAM_CHUNK):
        rows = np.concatenate([states[at:at + STREAM_CHUNK], inputs[at:at + STREAM_CHUNK]], axis=1)
        run = _stream(elf, rows.astype("<f4").tobytes(), len(rows), MARK_STEP, MARK_CAL, MARK_DONE, 40_000)
        (cal,) = marker_intervals(run.markers, *MARK_CAL)
        steps = [c - cal for c in marker_intervals(run.markers, *MARK_STEP)]
        raw = bytes(v for _, v, reg in run.data if reg == 1)
        cycles += steps
        results.append(np.frombuffer(raw, dtype="<f4").reshape(-1, 5))
        if len(steps) != len(rows):
            raise RuntimeError(f"streamed bench: {len(steps)} steps for {len(rows)} cases")
    return StreamRun(np.array(cycles, dtype=np.int64), np.concatenate(results), elf)


def fixed_stream_elf(spec: PlantSpec, options: ControllerOptions | None = None, fixed: FixedOptions | None = None,
                     build_dir: Path | None = None) -> tuple[Path, object]:
    """firmware/bench_fixed/bench_fixed_stream.c built for this design: (ELF, FixedBuild)."""
    build = cached_build(spec, options, fixed)
    files, _ = _bench_files(build, 8)
    macros = [line for line in files.pop("bench_fixed_data.h").splitlines()
              if line.startswith(("#define BENCH_STATE_", "#include <avr/pgmspace.h>"))]
    files["bench_fixed_stream.h"] = "/* bench_fixed_stream.h: generated by host/bench_avr.py */\n" + "\n".join(macros) + "\n"
    key = backends.content_hash(files, [(FIXED_BENCH_DIR / n).read_text() for n in ("bench_fixed_stream.c", "Makefile")])
    root = Path(build_dir) if build_dir else FIXED_BUILD_DIR
    work = root / f"{spec.name}-stream-{key[:16]}"
    elf = work / "bench_fixed_stream.elf"
    if not elf.exists():
        (work / "gen").mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            (work / "gen" / name).write_text(text)
        from kappa.host.emulator import EmulatorError

        cmd = ["make", "-s", "-C", str(FIXED_BENCH_DIR), f"BUILD={work}", f"GEN={work / 'gen'}",
               f"DATA={work / 'gen'}", str(elf)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise EmulatorError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")
    return elf, build


def fixed_cases_from_float(build, cases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float cases (N, 8: state xh1-3, y, gyro, r, rd, rdd) in the fixed step's integers: the
    state rounded to its formats and clamped to the saturation box (as kappa_state_init), the
    inputs as kappa_input_q (bench_cases.to_q). Returns states (N, 3) and q inputs (N, 5)."""
    from kappa.codegen.fixed.backend import signal_formats

    design = build.design
    program = design.chosen.program
    cases = np.asarray(cases, dtype=np.float32)
    states = np.zeros((len(cases), 3), dtype=np.int64)
    for e, f in enumerate(program.state_formats):
        lo_q, hi_q = saturation_box(design, program, e)
        states[:, e] = to_q(cases[:, e], f.f, lo_q, hi_q)
    sig = {s["name"]: s for s in build.context["signals"]}
    sfmt = signal_formats(design, program)
    inputs = np.stack([to_q(cases[:, 3 + j], sfmt[n].f, sig[n]["lo_q"], sig[n]["hi_q"])
                       for j, n in enumerate(SIGNALS)], axis=1)
    return states, inputs


def stream_fixed(elf: Path, states: np.ndarray, inputs_q: np.ndarray) -> StreamRun:
    """kappa_step_q on each (integer state (3,), Q inputs (5,)) case from its own state: exact
    cycles per call and the 8 integer results (u, u_unc, xh1-3, next state)."""
    states = np.asarray(states, dtype=np.int64).reshape(-1, 3)
    inputs_q = np.asarray(inputs_q, dtype=np.int64).reshape(-1, 5)
    cycles, results = [], []
    for at in range(0, len(states), STREAM_CHUNK):
        s, q = states[at:at + STREAM_CHUNK], inputs_q[at:at + STREAM_CHUNK]
        rows = np.zeros(len(s), dtype=[("s", "<i4", 3), ("q", "<i2", 5)])
        rows["s"], rows["q"] = s, q
        run = _stream(elf, rows.tobytes(), len(rows), (3, 4), (1, 2), 9, 5_000)
        (cal,) = marker_intervals(run.markers, 1, 2)
        steps = [c - cal for c in marker_intervals(run.markers, 3, 4)]
        if len(steps) != len(rows):
            raise RuntimeError(f"streamed fixed bench: {len(steps)} steps for {len(rows)} cases")
        cycles += steps
        results.append(np.array(_int32s(run.data, 1), dtype=np.int64).reshape(-1, 8))
    return StreamRun(np.array(cycles, dtype=np.int64), np.concatenate(results), elf)
