"""The "avr" and "host" sections of `kappa bench`, for both numerics: the step benches with their
targets (host.bench_avr), the step inside the whole firmware in closed loop (PIL on the emulated
board) and over a whole control period, and the float step's time on the host (SIL).

Keys are prefixed with the numeric (`float_step_cycles`, `fixed_step_cycles`, ...); host.commands.
bench assembles and prints them.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed.backend import cached_build
from kappa.codegen.fixed.design import FixedOptions
from kappa.codegen.spec import PlantSpec
from kappa.host.bench_avr import bench, fixed_benchmark, option_variants, step_path_cycles, step_profile, symbol_sizes
from kappa.host.bench_cases import recorded_inputs

#: the firmware's (not the bench's) markers: firmware/src/hal_system.h
HAL_MARK_STEP_BEGIN = 2
HAL_MARK_TICK_BEGIN, HAL_MARK_TICK_END = 11, 12
#: what `kappa bench --quick` measures the worst cases and idle fractions on: fig12 only, a
#: smaller search, one rate (the full run: bench_cases.WORST_CASE_EXPERIMENTS, the search's
#: defaults, IDLE_RATES_HZ)
QUICK = {"experiments": ("fig12",), "search": {"restarts": 100, "rounds": 3, "elite": 8, "children": 16},
         "rates_hz": (1000,)}
#: the issue's targets for the step's cycles on the AVR (default configuration), per numeric
TARGET_STEP_CYCLES = {"float": 3500, "fixed": 600}
TARGET_RATIO_TO_CASADI = 0.60
TARGET_STRETCH_CYCLES = 400  # the fixed step's stretch goal
TARGET_FRACTION_OF_FLOAT = 0.25  # the fixed step against the float one


# --------------------------------------------------------------------------- step benches
def benchmark(spec: PlantSpec, options: ControllerOptions | None = None, variants: bool = True,
              build_dir: Path | str | None = None, search: dict | None = None,
              experiments: tuple[str, ...] | None = None) -> dict:
    """The "avr" section of `kappa bench`: cycles and flash of the step, see `host.commands.bench`.

    `float_step_cycles` is the worst case (`worst_case_float`: min, median, max, max_input over
    the experiments' closed loops and the searched cases); casadi's baseline is its output for
    the same split as ours (`casadi_step_cycles`, derived constants outside the step), the one
    Function with the derived constants inside beside it as `casadi_unsplit_*`."""
    options = (options or ControllerOptions()).validate()
    inputs = recorded_inputs(spec, options)
    ours = bench(spec, options, "kappa", build_dir, inputs)
    casadi = bench(spec, options, "casadi", build_dir, inputs)
    split = bench(spec, options, "casadi-split", build_dir, inputs)
    worst = worst_case_float(spec, options, experiments, search=search, build_dir=build_dir)
    like_for_like = casadi_split_worst_case(spec, options, build_dir)
    ratio = ours.max_cycles / split.max_cycles
    out = {
        "options": options.label,
        "samples": len(ours.step_cycles),
        "float_step_cycles": worst,
        "float_step_cycles_samples_max": ours.max_cycles,
        "float_step_cycles_mean": round(ours.mean_cycles, 1),
        "float_step_cycles_min": min(ours.step_cycles),
        "float_kappa_cycles": max(ours.kappa_cycles),
        "casadi_step_cycles": split.max_cycles,
        "casadi_step_cycles_closed_loop": like_for_like["casadi"],
        "float_step_cycles_closed_loop_recorded": like_for_like["kappa"],
        "casadi_unsplit_step_cycles": casadi.max_cycles,
        "casadi_unsplit_step_cycles_mean": round(casadi.mean_cycles, 1),
        "float_to_casadi": round(ratio, 4),
        "float_to_casadi_closed_loop_max": round(like_for_like["kappa"]["max"] / like_for_like["casadi"]["max"], 4),
        "float_to_casadi_closed_loop_median": round(like_for_like["kappa"]["median"]
                                                    / like_for_like["casadi"]["median"], 4),
        "float_to_casadi_unsplit": round(ours.max_cycles / casadi.max_cycles, 4),
        "step_flash_bytes": ours.flash["step_bytes"],
        "controller_flash_bytes": ours.flash["controller_bytes"],
        "casadi_step_flash_bytes": split.flash["step_bytes"],
        "casadi_unsplit_step_flash_bytes": casadi.flash["step_bytes"],
        "timer1_agrees": ours.timer_agrees,
        "timer1_offset_cycles": ours.timer_offset,
        "targets": {
            "float_step_cycles_max": TARGET_STEP_CYCLES["float"],
            "float_to_casadi_max": TARGET_RATIO_TO_CASADI,
            "float_step_cycles_met": worst["max"] <= TARGET_STEP_CYCLES["float"],
            "float_to_casadi_met": ratio <= TARGET_RATIO_TO_CASADI,
            "float_to_casadi_unsplit_met": ours.max_cycles / casadi.max_cycles <= TARGET_RATIO_TO_CASADI,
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
                  float_cycles: int | None = None, search: dict | None = None,
                  experiments: tuple[str, ...] | None = None) -> dict:
    """The fixed-point entries of `kappa bench`'s "avr" section (keys prefixed fixed_).

    float_cycles : the float step's max cycles on the same recorded inputs (measured here with
        host.bench_avr.bench when not given).
    """
    options = (options or ControllerOptions()).validate()
    r = fixed_benchmark(spec, options, fixed)
    if float_cycles is None:
        float_cycles = bench(spec, options, "kappa", None, recorded_inputs(spec, options)).max_cycles
    build = cached_build(spec, options, fixed)
    sizes = symbol_sizes(Path(r["elf"]))
    step = max(r["step_cycles"])
    bounds = build.report["bounds"]
    c_step = fixed_benchmark(spec, options, fixed, c_step=True)   # avr-gcc's code, same inputs
    paths = step_path_cycles(build)
    worst = worst_case_fixed(spec, options, fixed, experiments, search=search)
    return {
        "fixed_step_cycles": worst,
        "fixed_step_cycles_samples_max": step,
        "fixed_avr_step": build.report["avr_step"],
        "fixed_step_cycles_c_step": max(c_step["step_cycles"]),
        "fixed_asm_to_c_step": round(step / max(c_step["step_cycles"]), 4),
        "fixed_c_step_vs_model_mismatches": c_step["mismatches"],
        "fixed_step_cycles_mean": round(float(np.mean(r["step_cycles"])), 1),
        "fixed_step_cycles_min": min(r["step_cycles"]),
        "fixed_step_path_cycles": paths,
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
            "fixed_step_cycles_max": TARGET_STEP_CYCLES["fixed"],
            "fixed_step_cycles_stretch": TARGET_STRETCH_CYCLES,
            "fixed_to_float_max": TARGET_FRACTION_OF_FLOAT,
            "fixed_step_cycles_met": worst["max"] <= TARGET_STEP_CYCLES["fixed"],
            "fixed_to_float_met": step <= TARGET_FRACTION_OF_FLOAT * float_cycles,
        },
    }


# --------------------------------------------------------------------------- the firmware and the host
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
    out[f"{numeric}_step_closed_loop_over_target"] = round(float(np.mean(cycles > TARGET_STEP_CYCLES[numeric])), 4)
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
                     manifest: dict | None = None, spec_name: str | None = None) -> dict:
    """The firmware's whole control period (encoder, gyro, reference, step, motor, telemetry,
    nested interrupts) at the fastest sample time the spec allows, with the periodic path, the
    gyro read every period and telemetry at 100 Hz, armed on the emulated board's pins: what is
    left of a period.

    From the firmware's TICK_BEGIN / TICK_END markers in simavr's log, over the periods that ran
    the step (`_steps` of them); `_counted` is the firmware's own maximum over all its periods
    (COUNTERS.period_cycles_max), which must agree to the cycle.

    sample_time_s: another sample time than the fastest; elf and manifest: firmware built
    otherwise (PlatformIO's, tests/firmware/test_platformio.py) instead of `firmware.build`'s;
    spec_name: what `firmware.build` builds (a spec file's path) when not spec.name.

    `_idle_fraction` is time asleep (the harness's --sleep-trace: cycles of simavr steps that
    began with the CPU asleep) over the armed periods that ran the step, first TICK_BEGIN to last
    TICK_END; `_idle_fraction_min` the least of any one period (TICK_BEGIN to the next);
    `_idle_fraction_ticks` the tick-based figure, 1 - mean work / period.
    """
    from kappa.host import firmware
    from kappa.host.board import Board, load_manifest
    from kappa.host.emulator import F_CPU_HZ
    from kappa.host.pins import PinPlant

    ts = sample_time_s or spec.tunable("sample_time").min
    if elf is None:
        built = firmware.build(spec=spec_name or spec.name, numeric=numeric)
        elf, manifest = built.elf, load_manifest(built.generated / "kappa_manifest.json")
    with PinPlant(spec, gyro=True) as plant:
        with Board.open("sim", manifest=manifest, elf=elf, extra_args=[*plant.harness_args, "--sleep-trace"]) as board:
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
            sleep_text = board.transport.board.markers_text()
    work = np.array(armed_periods(markers))
    idle = idle_fractions(markers, sleep_lines(sleep_text))
    period = ts * F_CPU_HZ
    return {f"{numeric}_period_cycles_max": int(work.max()), f"{numeric}_period_cycles_mean": round(float(work.mean()), 1),
            f"{numeric}_period_steps": int(work.size),
            f"{numeric}_period_cycles_max_counted": counters["period_cycles_max"],
            f"{numeric}_period_overruns": counters["overruns"], f"{numeric}_period_tx_dropped": counters["tx_dropped"],
            f"{numeric}_period_idle_fraction": idle["whole"], f"{numeric}_period_idle_fraction_min": idle["min"],
            f"{numeric}_period_idle_fraction_ticks": round(1 - float(work.mean()) / period, 4),
            "period_cycles_available": round(period), "period_sample_time_s": ts}


def sleep_lines(text: str) -> dict[int, int]:
    """{cycle: cycles asleep so far} from the harness's --sleep-trace lines."""
    out = {}
    for line in text.splitlines():
        if line.startswith("SLEEP "):
            _, cycle, slept = line.split()
            out[int(cycle)] = int(slept)
    return out


def idle_fractions(markers: list[tuple[int, int]], slept: dict[int, int]) -> dict:
    """Time asleep over the periods that ran the step (see period_benchmark): the whole window's
    fraction and the least of one period's (TICK_BEGIN to the next TICK_BEGIN)."""
    begins, stepped, current = [], set(), None
    for cycle, value in markers:
        if value == HAL_MARK_TICK_BEGIN:
            current = cycle
            begins.append(cycle)
        elif value == HAL_MARK_STEP_BEGIN and current is not None:
            stepped.add(current)
    windows = [(a, b) for a, b in zip(begins, begins[1:]) if a in stepped and a in slept and b in slept]
    if not windows:
        return {"whole": None, "min": None}
    first, last = windows[0][0], windows[-1][1]
    whole = (slept[last] - slept[first]) / (last - first)
    least = min((slept[b] - slept[a]) / (b - a) for a, b in windows)
    return {"whole": round(whole, 4), "min": round(least, 4)}


#: the rates `idle_benchmark` runs the firmware at (Hz)
IDLE_RATES_HZ = (500, 1000, 2000, 4000)


def fast_spec_file(spec: PlantSpec, sample_time_min_s: float) -> Path:
    """A copy of a built-in spec with the sample time's lower bound lowered (the one change),
    written under build/bench_specs/ for `kappa bench`'s rates the spec itself forbids."""
    from kappa.codegen import paths

    name = f"{spec.name[:10].rstrip('_')}_fast"   # spec names: up to 16 characters
    stem = f"{spec.name}_ts{round(sample_time_min_s * 1e6)}us"
    root = paths.build_dir("bench_specs")
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{stem}.py"
    text = (f'"""{spec.name} with sample_time down to {sample_time_min_s:g} s (kappa bench, issue #29)."""\n'
            "import dataclasses\n\nfrom kappa.codegen.specs import load_spec\n\n\n"
            "def build():\n"
            f"    spec = load_spec({spec.name!r})\n"
            f"    tunables = tuple(dataclasses.replace(t, min={sample_time_min_s!r}) if t.name == 'sample_time' else t\n"
            "                     for t in spec.tunables)\n"
            f"    return dataclasses.replace(spec, name={name!r}, tunables=tunables)\n")
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def idle_benchmark(spec: PlantSpec, numerics: tuple[str, ...] = ("float", "fixed"),
                   rates_hz: tuple[int, ...] = IDLE_RATES_HZ, duration_s: float = 1.0) -> dict:
    """`avr.idle_fraction`: {numeric: {"<rate>Hz": {...}}}, time asleep in the emulator per build
    and rate (period_benchmark: periodic path, gyro every period, telemetry at 100 Hz), with the
    tick-based figure, the least idle period and the overruns. A rate the spec's sample-time
    bound forbids runs on a copy of the spec with only that bound lowered (fast_spec_file), named
    in `spec`."""
    from kappa.codegen.specs import load_spec

    ts_min = spec.tunable("sample_time").min
    out: dict = {}
    for numeric in numerics:
        for rate in rates_hz:
            ts = 1.0 / rate
            used, name = spec, None
            if ts < ts_min - 1e-12:
                name = str(fast_spec_file(spec, min(ts, 1.0 / max(rates_hz))))
                used = load_spec(name)
            r = period_benchmark(used, numeric, duration_s, sample_time_s=ts, spec_name=name)
            out.setdefault(numeric, {})[f"{rate}Hz"] = {
                "idle_fraction": r[f"{numeric}_period_idle_fraction"],
                "idle_fraction_min": r[f"{numeric}_period_idle_fraction_min"],
                "idle_fraction_ticks": r[f"{numeric}_period_idle_fraction_ticks"],
                "overruns": r[f"{numeric}_period_overruns"],
                "period_cycles_max": r[f"{numeric}_period_cycles_max"],
                "period_cycles_max_counted": r[f"{numeric}_period_cycles_max_counted"],
                "period_cycles_available": r["period_cycles_available"],
                "spec": used.name if name is None else f"{used.name} (a copy of {spec.name} with sample_time >= "
                                                       f"{used.tunable('sample_time').min:g} s)",
            }
    return out


def host_benchmark(spec: PlantSpec, options: ControllerOptions | None = None, steps: int = 200_000) -> dict:
    """The "host" section: ns per generated float step, timed in a C loop inside the SIL library."""
    from kappa.host.sil import SilController

    controller = SilController(spec, options=options)
    inputs = recorded_inputs(spec, options)
    runs = [controller.time_step_ns(inputs, steps) for _ in range(5)]
    return {"float_step_ns": round(float(np.median(runs)), 2), "steps_timed": steps, "repeats": len(runs)}


# --------------------------------------------------------------------------- worst cases
def _stats(cycles: np.ndarray) -> dict:
    return {"min": int(cycles.min()), "median": float(np.median(cycles)), "max": int(cycles.max()),
            "cases": int(cycles.size)}


def worst_case_float(spec: PlantSpec, options: ControllerOptions | None = None,
                     experiments: tuple[str, ...] | None = None, search: dict | None = None,
                     build_dir: Path | str | None = None) -> dict:
    """`avr.float_step_cycles`: the float step's exact cycles over the closed-loop cases of
    `experiments` (host.bench_cases.experiment_cases, default WORST_CASE_EXPERIMENTS) and over
    the cases the search found (host.bench_search, options in `search`), each case stepped from
    its own recorded state by the streamed bench. min, median, max over both, with the case
    that gives the max (`max_input`: state, inputs and where it came from); `recorded` and
    `searched` the same per set, `by_experiment` per experiment."""
    from kappa.host.bench_avr import stream_elf, stream_float

    options = (options or ControllerOptions()).validate()
    elf = stream_elf(spec, options, "kappa", build_dir)
    return _worst_case(lambda x: stream_float(elf, x[:, :3], x[:, 3:]).step_cycles, spec, options, experiments, search)


def worst_case_fixed(spec: PlantSpec, options: ControllerOptions | None = None, fixed: FixedOptions | None = None,
                     experiments: tuple[str, ...] | None = None, search: dict | None = None) -> dict:
    """`avr.fixed_step_cycles`: kappa_step_q's exact cycles on the same cases as worst_case_float
    (the float closed loops' states and inputs in the step's integers, bench_avr.fixed_cases_from_float,
    so the fixed step is fed what the float loop saw, not its own loop) and over its own search
    in the same box; `all_paths` is [shortest, longest] of the step's own instructions over every
    path by the datasheet (bench_avr.step_path_cycles; the call not included)."""
    from kappa.host.bench_avr import fixed_cases_from_float, fixed_stream_elf, stream_fixed

    options = (options or ControllerOptions()).validate()
    elf, build = fixed_stream_elf(spec, options, fixed)

    def evaluate(x: np.ndarray) -> np.ndarray:
        return stream_fixed(elf, *fixed_cases_from_float(build, x)).step_cycles

    out = _worst_case(evaluate, spec, options, experiments, search)
    out["all_paths"] = step_path_cycles(build)
    return out


def _worst_case(evaluate, spec: PlantSpec, options: ControllerOptions, experiments: tuple[str, ...] | None,
                search: dict | None) -> dict:
    from kappa.host.bench_cases import WORST_CASE_EXPERIMENTS, experiment_cases
    from kappa.host.bench_search import declared_box, search_worst_case

    by_experiment, all_cycles, all_cases, sources = {}, [], [], []
    for name in experiments if experiments is not None else WORST_CASE_EXPERIMENTS:
        rec = experiment_cases(name)
        if rec["spec"] != spec.name or not len(rec["states"]):
            by_experiment[name] = {"cases": 0, "skipped": f"no kappa run of {spec.name} with the options "
                                   f"{options.label} (the bench firmware's)"}
            continue
        cases = np.concatenate([rec["states"], rec["inputs"]], axis=1)
        cycles = np.asarray(evaluate(cases), dtype=np.int64)
        by_experiment[name] = {**_stats(cycles), "runs": rec["labels"]}
        all_cycles.append(cycles)
        all_cases.append(cases)
        sources += [f"{name}: {rec['labels'][r]}" for r in rec["run"]]
    lo, hi = declared_box(spec, options)
    found = search_worst_case(evaluate, lo, hi, **(search or {}))
    recorded = np.concatenate(all_cycles) if all_cycles else np.zeros(0, dtype=np.int64)
    cycles = np.concatenate([recorded, found.cycles])
    cases = np.concatenate(all_cases + [found.cases]) if all_cases else found.cases
    sources += ["searched"] * len(found.cycles)
    k = int(np.argmax(cycles))
    return {
        **_stats(cycles),
        "max_input": _case(cases[k], sources[k]),
        "recorded": {**(_stats(recorded) if recorded.size else {}), "by_experiment": by_experiment},
        "searched": {**_stats(found.cycles), "rounds": found.rounds,
                     "box": {"lo": [float(v) for v in lo], "hi": [float(v) for v in hi]},
                     "max_input": _case(found.cases[found.best], "searched")},
    }


def casadi_split_worst_case(spec: PlantSpec, options: ControllerOptions | None = None,
                            build_dir: Path | str | None = None, experiment: str = "fig12") -> dict:
    """Like for like: kappa's float step and casadi's CodeGenerator output of the same split
    (derived constants outside the step) on the same closed-loop cases of `experiment`, side by
    side: {"kappa": stats, "casadi": stats}."""
    from kappa.host.bench_avr import stream_elf, stream_float
    from kappa.host.bench_cases import experiment_cases

    rec = experiment_cases(experiment)
    out = {}
    for key, implementation in (("kappa", "kappa"), ("casadi", "casadi-split")):
        elf = stream_elf(spec, options, implementation, build_dir)
        out[key] = {**_stats(stream_float(elf, rec["states"], rec["inputs"]).step_cycles), "experiment": experiment}
    return out


def _case(row: np.ndarray, source: str) -> dict:
    names = ("xh1", "xh2", "xh3", "y", "gyro", "r", "rd", "rdd")
    return {"source": source, **{n: float(v) for n, v in zip(names, np.asarray(row, dtype=np.float32))}}
