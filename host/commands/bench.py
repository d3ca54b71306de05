"""`kappa bench`: cycles on the emulated ATmega328P, host ns per step, and the NMPC ratios.

    kappa bench [--spec NAME|PATH] [--quick] [--no-variants] [--no-nmpc] [--no-dashboard] [--json]

`--json` prints one object with these sections (nested, not dotted keys):

    {"spec": ..., "hash32": ...,
     "avr":  {"float_step_cycles": {"min", "median", "max", "max_input", "recorded", "searched"},
              "fixed_step_cycles": {"min", "median", "max", "max_input", "all_paths"},
              "casadi_step_cycles", "casadi_unsplit_step_cycles", "step_flash_bytes", "float_to_casadi",
              "float_kappa_cycles", "firmware_sizes", "timer1_agrees", "targets",
              "idle_fraction": {"float"|"fixed": {"500Hz"|"1000Hz"|"2000Hz"|"4000Hz": {...}}},
              "variants": {"<discretisation>-<plain|model>-observer": {...}}, ...},
     "host": {"float_step_ns", ...},
     "generate": {"float_s", "fixed_cold_s", "fixed_warm_s", ...: generate_benchmark},
     "nmpc": {...sim.bench_nmpc.nmpc_benchmark(quick)...}  or {"skipped": reason},
     "tune": {"batch_sample_steps_per_s", "scalar_steps_per_s", "batch_to_scalar", ...: sim.tuning.bench},
     "dashboard": {"set_to_visible_ms": {"median", "max", ...}}  or {"skipped": reason},
     "sil": {"realtime_factor", ...}, "pil": {"realtime_factor", "per_step", "before", ...}: host.bench_pil}

so `avr.float_step_cycles.max` is obj["avr"]["float_step_cycles"]["max"]: the float step's worst
case over the closed loops of several experiments and a searched adversarial set
(bench_report.worst_case_float). AVR numbers are exact simavr cycles at 16 MHz, avr-gcc -Os;
the other step figures are over the 48 recorded samples (`float_step_cycles_samples_max`, mean and min alongside;
`float_step_cycles_closed_loop` is the firmware's own count over a 10 s closed loop on the board,
`fixed_step_cycles_closed_loop` the same with the fixed-point firmware):
"float" is the generated C, "casadi" casadi's CodeGenerator output of the same split as ours
(derived constants as an input: the like-for-like baseline), "casadi_unsplit" casadi's output of
the controller as one Function (the derived constants computed inside every step).
`dashboard.set_to_visible_ms`: a slider change on `kappa dashboard`'s page to the board's applied
value shown there, over 50 changes, in headless Chromium on the emulated board
(host/dashboard/bench.py).
"""

from __future__ import annotations

import argparse
import sys

from kappa.host.commands.common import add_spec_argument, print_json


def register(sub) -> None:
    parser = sub.add_parser("bench", help="cycle counts on the emulated MCU, host timing, NMPC ratios")
    add_spec_argument(parser)
    parser.add_argument("--quick", action="store_true",
                        help="shorter NMPC benchmark; worst cases over fig12 and a small search, idle at 1 kHz only,"
                             " no per-variant firmware sizes")
    parser.add_argument("--no-variants", action="store_true", help="only the default options on the AVR")
    parser.add_argument("--no-nmpc", action="store_true", help="skip the NMPC benchmark")
    parser.add_argument("--no-dashboard", action="store_true", help="skip the dashboard's benchmark (a browser)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.set_defaults(func=run)


def collect(spec_name: str, quick: bool = False, variants: bool = True, nmpc: bool = True,
            dashboard: bool = True) -> dict:
    from kappa.codegen import backends
    from kappa.codegen.specs import load_spec
    from kappa.host import bench_report, emulator

    spec = load_spec(spec_name)
    result: dict = {"spec": spec.name, "hash32": f"0x{spec.hash32:08X}"}
    missing = emulator.missing_tools()
    if missing:
        result["avr"] = {"skipped": f"missing {', '.join(missing)}; install with: {emulator.APT_HINT}"}
    else:
        q = bench_report.QUICK if quick else {}
        worst = {"experiments": q.get("experiments"), "search": q.get("search")}
        avr = result["avr"] = bench_report.benchmark(spec, variants=variants, **worst)
        avr.update(_firmware_size(spec_name, every_variant=not quick))
        avr.update(bench_report.bench_section(spec, float_cycles=avr["float_step_cycles_samples_max"], **worst))
        for numeric in backends.NUMERICS:
            avr.update(bench_report.closed_loop_benchmark(spec, numeric=numeric))
        avr["fixed_to_float_closed_loop"] = round(avr["fixed_step_cycles_closed_loop"]
                                                  / avr["float_step_cycles_closed_loop"], 4)
        for numeric in backends.NUMERICS:
            avr.update(bench_report.period_benchmark(spec, numeric))
        avr["idle_fraction"] = bench_report.idle_benchmark(spec, tuple(backends.NUMERICS),
                                                           q.get("rates_hz", bench_report.IDLE_RATES_HZ))
        from kappa.host.bench_pil import pil_section

        result.update(pil_section(spec_name))   # "sil" and "pil": fig12's realtime factors, side by side
    result["host"] = bench_report.host_benchmark(spec)
    from kappa.sim.tuning.bench import tune_benchmark  # kappa tune's batch against the scalar simulation

    result["tune"] = tune_benchmark()
    result["generate"] = generate_benchmark(spec_name)
    if nmpc:
        try:
            from kappa.sim.bench_nmpc import nmpc_benchmark
        except ImportError as exc:
            result["nmpc"] = {"skipped": f"sim.bench_nmpc not available ({exc})"}
        else:
            nmpc_result = nmpc_benchmark(quick)
            # sim.bench_nmpc returns {"nmpc": {...}}: keep one level of nesting
            result["nmpc"] = nmpc_result.get("nmpc", nmpc_result) if isinstance(nmpc_result, dict) else nmpc_result
    else:
        result["nmpc"] = {"skipped": "--no-nmpc"}
    if dashboard:
        from kappa.host.dashboard.bench import set_to_visible_benchmark

        result["dashboard"] = set_to_visible_benchmark()
    else:
        result["dashboard"] = {"skipped": "--no-dashboard"}
    return result


def generate_benchmark(spec_name: str) -> dict:
    """Seconds to generate the C for a spec with the default options, side by side in this
    process: the float back end (`float_s`), the fixed-point one with an empty design cache
    (`fixed_cold_s`: the search, the AVR step's variants, the proof, the files and the cache
    entry) and again with that entry on disk but nothing remembered in memory (`fixed_warm_s`:
    what a second `kappa generate --numeric fixed` does). Wall-clock (perf_counter) on a machine
    that may be shared; the process CPU time of each is given too (`*_cpu_s`), and
    `fixed_warm_process_s` is a whole `kappa generate --numeric fixed` process reading the entry
    (interpreter start and imports included)."""
    import os
    import subprocess
    import tempfile
    import time
    from pathlib import Path

    from kappa.codegen import generate as gen
    from kappa.codegen.controller import ControllerOptions
    from kappa.codegen.fixed import cache
    from kappa.codegen.fixed.backend import forget_builds, generate_fixed
    from kappa.codegen.specs import load_spec

    spec = load_spec(spec_name)
    options = ControllerOptions()
    out: dict = {"spec": spec.name, "options": options.label}

    def timed(key: str, work) -> None:
        wall, cpu = time.perf_counter(), time.process_time()
        work()
        out[f"{key}_s"] = round(time.perf_counter() - wall, 3)
        out[f"{key}_cpu_s"] = round(time.process_time() - cpu, 3)

    with tempfile.TemporaryDirectory(prefix="kappa-bench-generate-") as tmp:
        root = Path(tmp)
        timed("float", lambda: gen.generate(spec, options, root / "float"))
        with cache.using_root(root / "build" / "fixed_design"):
            forget_builds()
            timed("fixed_cold", lambda: generate_fixed(spec, options, root / "cold"))
            forget_builds()
            timed("fixed_warm", lambda: generate_fixed(spec, options, root / "warm"))
        forget_builds()
        out["fixed_warm_same_files"] = all((root / "cold" / n).read_bytes() == (root / "warm" / n).read_bytes()
                                           for n in os.listdir(root / "cold"))
        env = dict(os.environ, KAPPA_BUILD_DIR=str(root / "build"))
        cmd = [sys.executable, "-m", "kappa.host.cli", "generate", "--spec", spec_name, "--numeric", "fixed",
               "--out", str(root / "process"), "--json"]
        wall = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        out["fixed_warm_process_s"] = round(time.perf_counter() - wall, 3)
        out["fixed_warm_process_read_the_cache"] = done.returncode == 0 and '"design_from_cache": true' in done.stdout
    out["fixed_cold_to_float"] = round(out["fixed_cold_s"] / out["float_s"], 2)
    out["fixed_warm_to_float"] = round(out["fixed_warm_s"] / out["float_s"], 2)
    out["targets"] = {"fixed_cold_s_max": 10.0, "fixed_warm_s_max": 1.0,
                      "fixed_cold_met": out["fixed_cold_s"] <= 10.0, "fixed_warm_met": out["fixed_warm_s"] <= 1.0}
    return out


def _firmware_size(spec_name: str, every_variant: bool = True) -> dict:
    """Flash and static SRAM of the whole firmware (avr-size) for this spec's default options."""
    from kappa.host import firmware

    built = firmware.build(spec=spec_name)
    return {"firmware_flash_bytes": built.flash_bytes, "firmware_sram_bytes": built.sram_bytes,
            "firmware_flash_total": firmware.FLASH_BYTES, "firmware_sram_total": firmware.SRAM_BYTES,
            "firmware_sizes": firmware_sizes() if every_variant else {"skipped": "--quick"}}


def firmware_sizes() -> dict:
    """Flash and static SRAM (avr-size) of every firmware variant: each shipped spec, each numeric
    back end, default options: {spec: {numeric: {"flash_bytes", "sram_bytes"}}}."""
    from kappa.codegen import backends
    from kappa.codegen.specs import BUILTIN_SPECS
    from kappa.host import firmware

    out: dict = {}
    for name in BUILTIN_SPECS:
        for numeric in backends.NUMERICS:
            built = firmware.build(spec=name, numeric=numeric)
            out.setdefault(name, {})[numeric] = {"flash_bytes": built.flash_bytes, "sram_bytes": built.sram_bytes}
    return out


def run(args: argparse.Namespace) -> int:
    from kappa.host.progress import step

    with step("kappa bench", "measuring (the AVR on simavr, the host, the NMPC: minutes)"):
        result = collect(args.spec, quick=args.quick, variants=not args.no_variants, nmpc=not args.no_nmpc,
                         dashboard=not args.no_dashboard)
    if args.json:
        print_json(result)
        return 0
    print_summary(result)
    return 0


def print_summary(result: dict) -> None:
    """The human-readable form of `collect`'s result (what `kappa bench` prints without --json)."""
    avr = result["avr"]
    if "skipped" in avr:
        print(f"avr: skipped: {avr['skipped']}", file=sys.stderr)
    else:
        t = avr["targets"]
        print(f"AVR (simavr, ATmega328P 16 MHz, avr-gcc -Os), {result['spec']} {avr['options']}:")
        w = avr["float_step_cycles"]
        print(f"  float step        {w['max']:6d} cycles worst case ({w['max_input']['source']}), median "
              f"{w['median']:.0f}, min {w['min']} over {w['cases']} closed-loop and searched cases"
              f"  (target <= {t['float_step_cycles_max']}: {'met' if t['float_step_cycles_met'] else 'NOT met'};"
              f" recorded max {w['recorded'].get('max')}, searched max {w['searched']['max']})")
        print(f"  float step, loop  {avr['float_step_cycles_closed_loop']:6d} cycles max, "
              f"{avr['float_step_cycles_closed_loop_mean']:.0f} mean in closed loop on the board (PIL, quantised "
              f"encoder; {100 * avr['float_step_closed_loop_over_target']:.0f} % of steps above the target)")
        c, k = avr["casadi_step_cycles_closed_loop"], avr["float_step_cycles_closed_loop_recorded"]
        print(f"  casadi step       {avr['casadi_step_cycles']:6d} cycles max, same split as ours (float / casadi = "
              f"{avr['float_to_casadi']:.2f}, target <= {t['float_to_casadi_max']:.2f}: "
              f"{'met' if t['float_to_casadi_met'] else 'NOT met'}); over {c['experiment']}: casadi "
              f"{c['min']}/{c['median']:.0f}/{c['max']}, float {k['min']}/{k['median']:.0f}/{k['max']} (min/median/max)")
        print(f"  casadi unsplit    {avr['casadi_unsplit_step_cycles']:6d} cycles max, derived constants inside"
              f" the step (float / casadi unsplit = {avr['float_to_casadi_unsplit']:.2f})")
        print(f"  kappa (eq. 22)    {avr['float_kappa_cycles']:6d} cycles max, outside the step")
        print(f"  step flash        {avr['step_flash_bytes']:6d} bytes (controller {avr['controller_flash_bytes']})")
        print(f"  fixed step        {avr['fixed_step_cycles']['max']:6d} cycles max (fixed / float = "
              f"{avr['fixed_to_float']:.2f}), |u - u_real| <= {avr['fixed_u_bound_default']:.3g} N m at the"
              f" defaults, {avr['fixed_u_bound']:.3g} N m over the whole tunable range")
        print(f"    kappa_step_q on the AVR: {avr['fixed_avr_step']}; the C step compiled by avr-gcc takes"
              f" {avr['fixed_step_cycles_c_step']} cycles max (generated / C = {avr['fixed_asm_to_c_step']:.2f})")
        if "fixed_step_cycles_without_innovation_limit" in avr:
            print(f"    without the ESO innovation limit (the paper's ESO: the innovation spans the position box)"
                  f" {avr['fixed_step_cycles_without_innovation_limit']} cycles, |u - u_real| <= "
                  f"{avr['fixed_u_bound_default_without_innovation_limit']:.3g} N m at the defaults")
        if "fixed_step_cycles_at_loose_budget" in avr:
            from kappa.host.bench_report import LOOSE_BUDGET_FACTOR

            print(f"    designed for a {LOOSE_BUDGET_FACTOR}x looser torque budget (formats only; |u - u_real| <= "
                  f"{avr['fixed_u_bound_default_at_loose_budget']:.3g} N m at the defaults)"
                  f" {avr['fixed_step_cycles_at_loose_budget']} cycles: the floor of this step's structure")
        if avr.get("fixed_step_path_cycles"):
            shortest, longest = avr["fixed_step_path_cycles"]
            print(f"    its paths at the defaults: {shortest} to {longest} cycles of its own instructions (the"
                  f" longest: all three ESO states saturating in one step), measured {avr['fixed_step_cycles_min']}"
                  f" to {avr['fixed_step_cycles']['max']} with the call on the recorded inputs; target <= "
                  f"{avr['fixed_targets']['fixed_step_cycles_max']}: "
                  f"{'met' if avr['fixed_targets']['fixed_step_cycles_met'] else 'NOT met'}")
        sections = ", ".join(f"{r['section'].removeprefix('until ')} {r['cycles']:.0f}"
                             for r in avr["fixed_step_sections"])
        print(f"    by section: {sections}")
        print(f"  fixed step, loop  {avr['fixed_step_cycles_closed_loop']:6d} cycles max, "
              f"{avr['fixed_step_cycles_closed_loop_mean']:.0f} mean in the fixed-point firmware, same loop"
              f" (fixed / float = {avr['fixed_to_float_closed_loop']:.2f} of the maxima)")
        print(f"  control period    {avr['float_period_cycles_max']:6d} cycles max float, "
              f"{avr['fixed_period_cycles_max']} fixed, of {avr['period_cycles_available']} at Ts = "
              f"{avr['period_sample_time_s']:g} s (periodic path, gyro, telemetry 100 Hz; overruns "
              f"{avr['float_period_overruns']} / {avr['fixed_period_overruns']})")
        print(f"  firmware          {avr['firmware_flash_bytes']:6d} B flash of {avr['firmware_flash_total']},"
              f" {avr['firmware_sram_bytes']} B static SRAM of {avr['firmware_sram_total']}")
        for name, by_numeric in avr.get("firmware_sizes", {}).items():
            if name == "skipped":
                continue
            sizes = ", ".join(f"{numeric} {v['flash_bytes']} B flash / {v['sram_bytes']} B SRAM"
                              for numeric, v in by_numeric.items())
            print(f"    {name}: {sizes}")
        for numeric, by_rate in avr.get("idle_fraction", {}).items():
            cells = ", ".join(f"{rate} {100 * v['idle_fraction']:.1f} % ({v['overruns']} overruns)"
                              if v["idle_fraction"] is not None else f"{rate} -" for rate, v in by_rate.items())
            print(f"  idle ({numeric:5s})     asleep: {cells}")
        for label, row in avr.get("variants", {}).items():
            print(f"  {label:24s} float {row['float_step_cycles']:6d}  casadi {row['casadi_step_cycles']:6d}"
                  f"  ratio {row['float_to_casadi']:.2f}  flash {row['step_flash_bytes']}")
    if "pil" in result:
        from kappa.host.bench_pil import summary_lines

        for line in summary_lines(result):
            print(line)
    print(f"host: float step {result['host']['float_step_ns']} ns")
    g = result["generate"]
    print(f"generate ({g['spec']}, {g['options']}): float {g['float_s']:.2f} s, fixed point {g['fixed_cold_s']:.2f} s"
          f" cold (target <= {g['targets']['fixed_cold_s_max']:g}: {'met' if g['targets']['fixed_cold_met'] else 'NOT met'}),"
          f" {g['fixed_warm_s']:.2f} s from the design cache (target <= {g['targets']['fixed_warm_s_max']:g}:"
          f" {'met' if g['targets']['fixed_warm_met'] else 'NOT met'}; {g['fixed_warm_process_s']:.2f} s as a whole"
          f" process); CPU {g['fixed_cold_cpu_s']:.2f} s / {g['fixed_warm_cpu_s']:.2f} s")
    nmpc = result["nmpc"]
    if "skipped" in nmpc:
        print(f"nmpc: skipped: {nmpc['skipped']}")
    else:
        print(f"NMPC vs closed form ({nmpc['scenario']}, Ts {nmpc['sample_time_s']:g} s, {nmpc['duration_s']:g} s):")
        for solver in ("sqpmethod", "ipopt"):
            print(f"  {solver:9s} per step {nmpc[f'{solver}_per_step_ratio']:7.0f}x slower,"
                  f" whole scenario {nmpc[f'{solver}_scenario_ratio']:7.0f}x slower")
        print(f"  (paper: {nmpc['paper_scenario_ratio']:.0f}x for the whole simulation)")
    dash = result.get("dashboard", {})
    if "skipped" in dash:
        print(f"dashboard: skipped: {dash['skipped']}")
    elif dash:
        d = dash["set_to_visible_ms"]
        print(f"dashboard: slider change to the applied value on the page, {d['changes']} changes of"
              f" {d['parameter']}: median {d['median']:.0f} ms, max {d['max']:.0f} ms (target median <"
              f" {d['target_median_ms']:g} ms: {'met' if d['target_met'] else 'NOT met'})")
