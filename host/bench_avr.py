"""Exact cycle counts of the controller step on an emulated ATmega328P (simavr, 16 MHz).

For one spec and option set this module

1. records controller inputs (y, gyro, r, rd, rdd) from a closed-loop run of the Python
   reference controller on the nominal plant (`recorded_inputs`);
2. builds the bench firmware (firmware/bench: one main, one adapter per implementation) with
   avr-gcc -Os against the generated float C (`kappa`), or casadi's own CodeGenerator output
   (`casadi_real=float`, `casadi_int=int`) of the same Functions: the step with the derived
   constants computed inside it (`casadi`, the controller as one casadi Function: the baseline
   of the 60 % target), or the same derived/step split as ours (`casadi-split`);
3. runs it in the simavr harness (`host.emulator.run_cycles`) and reads back the GPIOR0 cycle
   markers, the Timer1 counts (GPIOR2) and the results (GPIOR1) of every step.

Step cycles are (end marker - begin marker) - (the same for an empty interval), per recorded
sample: the call of the step with its argument set-up, nothing else. Timer1 gives the same
numbers from inside the firmware (up to a constant offset, see `BenchRun.timer_agrees`).
Builds are cached by content hash under build/bench/.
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

from kappa.codegen import paths
from kappa.codegen import generate as gen
from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.spec import PlantSpec
from kappa.sim.interfaces import Measurement, ReferenceSample
from kappa.sim.kappa_controller import KappaController

BENCH_DIR = paths.FIRMWARE_DIR / "bench"
DEFAULT_BUILD_DIR = paths.build_dir("bench")
SAMPLES = 48
MARK_CAL = (1, 2)
MARK_STEP = (3, 4)
MARK_KAPPA = (5, 6)
MARK_DONE = 7
#: the firmware's (not the bench's) markers: firmware/src/hal_system.h
HAL_MARK_STEP_BEGIN = 2
HAL_MARK_TICK_BEGIN, HAL_MARK_TICK_END = 11, 12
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


# --------------------------------------------------------------------------- recorded inputs
def recorded_inputs(spec: PlantSpec, options: ControllerOptions | None = None, samples: int = SAMPLES,
                    stride: int = 10) -> np.ndarray:
    """(samples, 5) float32 rows y, gyro, r, rd, rdd from a closed loop of the Python controller.

    Reference 0.3 + 0.8 sin(2 pi 0.5 t) from rest at 0: saturated at first, then tracking;
    every `stride`-th control sample is kept. The plant is the spec's nominal model (RK4).
    """
    controller = KappaController(spec, options=options)
    ts = controller.sample_time
    plant = spec.plant_function()
    p = spec.physical_nominal
    x = np.zeros(2)
    w = 2 * math.pi * 0.5
    rows = []
    controller.reset(Measurement(0.0, 0.0, 0.0), ReferenceSample(0.3, 0.8 * w, 0.0))
    for k in range(samples * stride):
        t = k * ts
        ref = ReferenceSample(0.3 + 0.8 * math.sin(w * t), 0.8 * w * math.cos(w * t), -0.8 * w * w * math.sin(w * t))
        meas = Measurement(t, float(x[0]), float(x[1]))
        u = controller.step(meas, ref).torque
        if k % stride == 0:
            rows.append([meas.position, meas.gyro, ref.r, ref.rd, ref.rdd])
        f = lambda xx: np.array(plant(xx, u, 0.0, p)).ravel()  # noqa: E731
        k1 = f(x)
        k2 = f(x + 0.5 * ts * k1)
        k3 = f(x + 0.5 * ts * k2)
        k4 = f(x + ts * k3)
        x = x + ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(rows, dtype=np.float32)


# --------------------------------------------------------------------------- sources
def casadi_functions(spec: PlantSpec, options: ControllerOptions | None = None,
                     composed: bool = True) -> list[ca.Function]:
    """The Functions handed to casadi's CodeGenerator, with casadi's default options.

    composed: kappa_casadi_step(state, y, gyro, r, rd, rdd, tunables) = step(..., derived(tunables)),
    the controller as one casadi Function (the derived constants are recomputed every call);
    otherwise the same split as the float back end: kappa_casadi_derived(tunables) and
    kappa_casadi_step(state, y, gyro, r, rd, rdd, derived). The step has the float C's outputs
    (controller.step without kappa).
    """
    fns = gen.emitted_functions(spec, options)
    derived = _casadi_copy("kappa_casadi_derived", fns.derived)
    if not composed:
        return [derived, _casadi_copy("kappa_casadi_step", fns.step)]
    step = fns.step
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


def _casadi_sizes(spec: PlantSpec, options: ControllerOptions | None) -> dict[str, int]:
    fs = casadi_functions(spec, options, True) + casadi_functions(spec, options, False)
    return {
        "arg": max(f.sz_arg() for f in fs), "res": max(f.sz_res() for f in fs),
        "iw": max(f.sz_iw() for f in fs), "w": max(f.sz_w() for f in fs),
    }


def inputs_header(spec: PlantSpec, options: ControllerOptions | None, inputs: np.ndarray) -> str:
    """bench_inputs.h: the recorded inputs, the tunable defaults and casadi's work sizes."""
    from kappa.codegen.float_c import c_float

    controller = Controller(spec, options)
    sizes = _casadi_sizes(spec, options)
    env = gen.template_environment()
    return env.get_template("bench_inputs.h.j2").render(
        spec_name=spec.name, spec_hash=spec.hash, options_label=controller.options.label,
        generator_version=gen.GENERATOR_VERSION,
        rows=[", ".join(c_float(v) for v in row) for row in inputs],
        samples=len(inputs),
        tunables=", ".join(c_float(v) for v in controller.tunable_vector()),
        tunable_count=len(controller.tunable_names), derived_count=len(controller.derived_names),
        sizes=sizes,
    )


# --------------------------------------------------------------------------- build and run
def build_elf(spec: PlantSpec, options: ControllerOptions | None = None, implementation: str = "kappa",
              build_dir: Path | str | None = None, inputs: np.ndarray | None = None) -> Path:
    """Build (or reuse) the bench ELF for one implementation; returns its path."""
    from kappa.host import emulator

    if implementation not in IMPLEMENTATIONS:
        raise ValueError(f"implementation {implementation!r}: choose from {IMPLEMENTATIONS}")
    options = (options or ControllerOptions()).validate()
    inputs = recorded_inputs(spec, options) if inputs is None else inputs
    sources = {"bench_inputs.h": inputs_header(spec, options, inputs)}
    adapter = "kappa" if implementation == "kappa" else "casadi"
    if implementation == "kappa":
        sources.update({k: v for k, v in gen.render(spec, options).items() if k.endswith((".c", ".h"))})
    else:
        sources.update(casadi_sources(spec, options, composed=implementation == "casadi"))
    fixed = [(BENCH_DIR / n).read_text() for n in ("Makefile", "bench.h", "bench_main.c", f"bench_{adapter}.c")]
    key = gen.content_hash(sources, fixed + [_avr_gcc_id()])[:16]
    root = Path(build_dir) if build_dir is not None else DEFAULT_BUILD_DIR
    work = root / f"{spec.name}-{options.label}-{implementation}-{key}"
    elf = work / f"bench_{adapter}.elf"
    if elf.exists():
        return elf
    work.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        (work / name).write_text(text)
    composed = "1" if implementation == "casadi" else "0"
    emulator.run_make(BENCH_DIR, str(elf), f"GEN={work}", f"DATA={work}", f"CASADI={work}",
                      f"CASADI_COMPOSED={composed}", build_dir=work)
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


# --------------------------------------------------------------------------- the whole benchmark
#: the issue's targets for the default configuration
TARGET_STEP_CYCLES = 3500
TARGET_RATIO_TO_CASADI = 0.60


def benchmark(spec: PlantSpec, options: ControllerOptions | None = None, variants: bool = True,
              build_dir: Path | str | None = None) -> dict:
    """The "avr" section of `kappa bench`: cycles and flash of the step, see `host.commands.bench`."""
    options = (options or ControllerOptions()).validate()
    inputs = recorded_inputs(spec, options)
    ours = bench(spec, options, "kappa", build_dir, inputs)
    casadi = bench(spec, options, "casadi", build_dir, inputs)
    split = bench(spec, options, "casadi-split", build_dir, inputs)
    ratio = ours.max_cycles / casadi.max_cycles
    out = {
        "options": options.label,
        "samples": len(ours.step_cycles),
        "float_step_cycles": ours.max_cycles,
        "float_step_cycles_mean": round(ours.mean_cycles, 1),
        "float_step_cycles_min": min(ours.step_cycles),
        "float_kappa_cycles": max(ours.kappa_cycles),
        "casadi_step_cycles": casadi.max_cycles,
        "casadi_step_cycles_mean": round(casadi.mean_cycles, 1),
        "casadi_split_step_cycles": split.max_cycles,
        "float_to_casadi": round(ratio, 4),
        "float_to_casadi_split": round(ours.max_cycles / split.max_cycles, 4),
        "step_flash_bytes": ours.flash["step_bytes"],
        "controller_flash_bytes": ours.flash["controller_bytes"],
        "casadi_step_flash_bytes": casadi.flash["step_bytes"],
        "casadi_split_step_flash_bytes": split.flash["step_bytes"],
        "timer1_agrees": ours.timer_agrees,
        "timer1_offset_cycles": ours.timer_offset,
        "targets": {
            "float_step_cycles_max": TARGET_STEP_CYCLES,
            "float_to_casadi_max": TARGET_RATIO_TO_CASADI,
            "float_step_cycles_met": ours.max_cycles <= TARGET_STEP_CYCLES,
            "float_to_casadi_met": ratio <= TARGET_RATIO_TO_CASADI,
        },
    }
    if variants:
        table = {}
        for variant in option_variants():
            rows = recorded_inputs(spec, variant)
            mine = bench(spec, variant, "kappa", build_dir, rows)
            theirs = bench(spec, variant, "casadi", build_dir, rows)
            table[variant.label] = {
                "float_step_cycles": mine.max_cycles,
                "float_step_cycles_mean": round(mine.mean_cycles, 1),
                "casadi_step_cycles": theirs.max_cycles,
                "float_to_casadi": round(mine.max_cycles / theirs.max_cycles, 4),
                "step_flash_bytes": mine.flash["step_bytes"],
            }
        out["variants"] = table
    return out


def closed_loop_benchmark(spec: PlantSpec, duration_s: float = 10.0, numeric: str = "float") -> dict:
    """Cycles of the step inside the firmware, in closed loop (PIL on the emulated board).

    The recorded inputs above come from a loop with exact sensors; here the plant is read
    through the default sensors (0.3 deg encoder, 50 Hz gyro), tracking the same reference.
    A soft-float sum costs more when it cancels bits (avr-libc normalises at 9 cycles a bit;
    the step's kappa_add / kappa_sub do it a byte and a nibble at a time where the result is
    exact), so a loop that tracks well (tiny innovations and errors) costs more per step than
    the recorded transient: this is the figure to budget a control period with. The firmware counts its
    call site too (the bench's figure + 6 cycles, tests/test_firmware_loop.py). With numeric
    "fixed" the firmware runs the fixed-point controller and times kappa_step_q (keys
    fixed_step_*; + 9 cycles of call site, tests/test_firmware_fixed.py).
    """
    from kappa.host.pil import pil_session
    from kappa.sim.plant import PlantModel
    from kappa.sim.references import Harmonic
    from kappa.sim.sensors import SensorSuite
    from kappa.sim.simulate import simulate

    with pil_session("sim", spec_name=spec.name, numeric=numeric) as backend:
        controller = backend(spec, None, None, "bench-closed-loop")
        simulate(controller, PlantModel(spec), Harmonic(0.8, 0.5, 0.3), duration_s, SensorSuite())
    cycles = np.array(controller.cycles)
    out = {
        f"{numeric}_step_cycles_closed_loop": int(cycles.max()),
        f"{numeric}_step_cycles_closed_loop_mean": round(float(cycles.mean()), 1),
        f"{numeric}_step_cycles_closed_loop_steps": int(cycles.size),
    }
    if numeric == "float":
        out["float_step_closed_loop_over_target"] = round(float(np.mean(cycles > TARGET_STEP_CYCLES)), 4)
    return out


def armed_periods(markers: list[tuple[int, int]]) -> list[int]:
    """Cycles of each control period's work that ran the step (TICK_BEGIN ... STEP_BEGIN ...
    TICK_END in the firmware's marker log)."""
    out, start, stepped = [], None, False
    for cycle, value in markers:
        if value == HAL_MARK_TICK_BEGIN:
            start, stepped = cycle, False
        elif value == HAL_MARK_STEP_BEGIN and start is not None:
            stepped = True
        elif value == HAL_MARK_TICK_END and start is not None:
            if stepped:
                out.append(cycle - start)
            start = None
    return out


def period_benchmark(spec: PlantSpec, numeric: str = "float", duration_s: float = 2.0, *,
                     sample_time_s: float | None = None, elf: Path | None = None,
                     manifest: dict | None = None) -> dict:
    """The firmware's whole control period (encoder, gyro, reference, step, motor, telemetry,
    nested interrupts) at the fastest sample time the spec allows, with the periodic path, the
    gyro read every period and telemetry at 100 Hz, armed on the emulated board's pins: what is
    left of a period.

    From the firmware's TICK_BEGIN / TICK_END markers in simavr's log, over the periods that ran
    the step (`_steps` of them); `_counted` is the firmware's own maximum over all its periods
    (COUNTERS.period_cycles_max), which must agree to the cycle.

    sample_time_s: another sample time than the fastest; elf and manifest: firmware built
    otherwise (PlatformIO's, tests/firmware/test_platformio.py) instead of `firmware.build`'s.
    """
    from kappa.host import firmware
    from kappa.host.board import Board, load_manifest
    from kappa.host.emulator import F_CPU_HZ
    from kappa.host.pins import PinPlant

    ts = sample_time_s or spec.tunable("sample_time").min
    if elf is None:
        built = firmware.build(spec=spec.name, numeric=numeric)
        elf, manifest = built.elf, load_manifest(built.generated / "kappa_manifest.json")
    with PinPlant(spec, gyro=True) as plant:
        with Board.open("sim", manifest=manifest, elf=elf, extra_args=plant.harness_args) as board:
            plant.start()
            board.param_set("heartbeat_timeout", 10.0)
            board.param_set("sample_time", ts)
            board.param_set("telemetry_decimation", round(0.01 / ts))   # 100 Hz
            board.param_set("gyro_enable", 1)
            board.param_set("reference_mode", 2)
            board.arm()
            plant.wait_until(duration_s, keepalive=board)
            board.disarm()
            counters = board.counters()
            markers = board.transport.board.markers()
    work = np.array(armed_periods(markers))
    return {f"{numeric}_period_cycles_max": int(work.max()), f"{numeric}_period_cycles_mean": round(float(work.mean()), 1),
            f"{numeric}_period_steps": int(work.size),
            f"{numeric}_period_cycles_max_counted": counters["period_cycles_max"],
            f"{numeric}_period_overruns": counters["overruns"], f"{numeric}_period_tx_dropped": counters["tx_dropped"],
            "period_cycles_available": round(ts * F_CPU_HZ), "period_sample_time_s": ts}


def host_benchmark(spec: PlantSpec, options: ControllerOptions | None = None, steps: int = 200_000) -> dict:
    """The "host" section: ns per generated float step, timed in a C loop inside the SIL library."""
    from kappa.host.sil import SilController

    controller = SilController(spec, options=options)
    inputs = recorded_inputs(spec, options)
    runs = [controller.time_step_ns(inputs, steps) for _ in range(5)]
    return {"float_step_ns": round(float(np.median(runs)), 2), "steps_timed": steps, "repeats": len(runs)}
