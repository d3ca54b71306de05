"""Exact cycle counts of the generated step on the emulated ATmega328P (simavr, avr-gcc -Os).

Numbers measured with avr-gcc 5.4.0 / avr-libc 2.0 / simavr 1.6 (max over the 48 recorded
samples, lever arm): default (current ESO) 3366, euler 3179, zoh 3287; model-assisted
5589-5737 (5348-5494 with avr-libc's cosf, whose last bits are not glibc's); casadi's
CodeGenerator output of the same step with the derived constants inside it 8404-14558; of the
same split as ours (derived precomputed) 3708, 10 % slower than ours.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.specs import load_spec
from kappa.host import bench_avr, bench_cases, bench_report
from kappa.host.sil import SilController

pytestmark = pytest.mark.avr

DEFAULT = ControllerOptions()
EULER = ControllerOptions(discretisation="euler")


@pytest.fixture(scope="module")
def default_runs():
    spec = load_spec()
    inputs = bench_cases.recorded_inputs(spec, DEFAULT)
    return {impl: bench_avr.bench(spec, DEFAULT, impl, inputs=inputs) for impl in bench_avr.IMPLEMENTATIONS}, inputs


def test_cycle_counts_are_exact_and_repeatable(default_runs):
    runs, inputs = default_runs
    again = bench_avr.run_elf(runs["kappa"].elf, "kappa", DEFAULT)
    assert again.step_cycles == runs["kappa"].step_cycles
    assert len(runs["kappa"].step_cycles) == len(inputs) == bench_cases.SAMPLES
    assert len(set(runs["kappa"].step_cycles)) > 10  # soft float: the cost depends on the data


def test_timer1_inside_the_firmware_agrees_with_the_markers(default_runs):
    runs, _ = default_runs
    for run in runs.values():
        assert run.timer_agrees, run.timer_offsets
        assert abs(run.timer_offset) <= 1


def test_avr_results_equal_the_host_build_of_the_same_c(default_runs):
    runs, inputs = default_runs
    host = SilController(load_spec()).sequence(inputs)
    avr = runs["kappa"].results
    np.testing.assert_allclose(avr[:, 0], host[:, 0], rtol=1e-5, atol=1e-6)   # u
    np.testing.assert_allclose(avr[:, 1], host[:, 1], rtol=1e-5, atol=1e-5)   # u_unc
    np.testing.assert_allclose(avr[:, 2:], host[:, 6:9], rtol=1e-5, atol=1e-4)  # ESO state
    casadi = runs["casadi"].results
    np.testing.assert_allclose(casadi[:, 0], host[:, 0], rtol=1e-5, atol=1e-5)


def test_generated_step_is_at_most_60_percent_of_casadi(default_runs):
    runs, _ = default_runs
    assert runs["kappa"].max_cycles <= bench_report.TARGET_RATIO_TO_CASADI * runs["casadi"].max_cycles
    # with the same split (derived constants precomputed) casadi's output is still slower
    assert runs["kappa"].max_cycles < runs["casadi-split"].max_cycles
    assert runs["kappa"].flash["step_bytes"] < runs["casadi"].flash["step_bytes"]


def test_default_step_budget_regression(default_runs):
    runs, _ = default_runs
    assert runs["kappa"].max_cycles <= 3420  # measured 3366 (simavr counts are exact: a guard of 54 cycles)
    assert max(runs["kappa"].kappa_cycles) <= 1000  # eq. 22, outside the step


def test_default_step_meets_3500(default_runs):
    """On the bench's recorded inputs (measured 3366). In closed loop with the quantised encoder
    the same step peaks higher (3445 in fig12): tests/test_pil.py::test_closed_loop_step_cycles_meet_3500."""
    runs, _ = default_runs
    assert runs["kappa"].max_cycles <= bench_report.TARGET_STEP_CYCLES["float"]


def test_euler_step_meets_3500():
    run = bench_avr.bench(load_spec(), EULER, "kappa")
    assert run.max_cycles <= bench_report.TARGET_STEP_CYCLES["float"]


@pytest.mark.parametrize("options", bench_avr.option_variants(), ids=lambda o: o.label)
def test_every_variant_beats_casadi(options):
    spec = load_spec()
    inputs = bench_cases.recorded_inputs(spec, options)
    ours = bench_avr.bench(spec, options, "kappa", inputs=inputs)
    theirs = bench_avr.bench(spec, options, "casadi", inputs=inputs)
    assert ours.max_cycles <= bench_report.TARGET_RATIO_TO_CASADI * theirs.max_cycles
    assert ours.max_cycles <= (4000 if not options.model_assisted else 6200)


def test_second_plant_benches_with_no_special_case():
    spec = load_spec("damped_pendulum")
    options = ControllerOptions(model_assisted=True)
    inputs = bench_cases.recorded_inputs(spec, options)
    ours = bench_avr.bench(spec, options, "kappa", inputs=inputs)
    theirs = bench_avr.bench(spec, options, "casadi", inputs=inputs)
    assert ours.max_cycles <= bench_report.TARGET_RATIO_TO_CASADI * theirs.max_cycles
    host = SilController(spec, options=options).sequence(inputs)
    np.testing.assert_allclose(ours.results[:, 0], host[:, 0], rtol=1e-4, atol=1e-5)


def test_kappa_bench_json(capsys):
    from kappa.host.cli import main

    assert main(["bench", "--json", "--quick", "--no-variants", "--no-nmpc", "--no-dashboard"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("float_step_cycles", "casadi_step_cycles", "step_flash_bytes", "float_to_casadi", "targets"):
        assert key in out["avr"]
    assert out["host"]["float_step_ns"] > 0
    assert out["nmpc"] == {"skipped": "--no-nmpc"}
    assert out["dashboard"] == {"skipped": "--no-dashboard"}     # tests/host/test_dashboard.py runs it
    # the 60 % target was set against casadi's one Function (derived constants in the step); against
    # the like-for-like split kappa's step is faster, not 60 % (issue #29)
    assert out["avr"]["targets"]["float_to_casadi_unsplit_met"]
    assert out["avr"]["float_to_casadi"] < 1
    worst = out["avr"]["float_step_cycles"]
    assert worst["min"] <= worst["median"] <= worst["max"] == max(worst["recorded"]["max"], worst["searched"]["max"])
    fixed = out["avr"]["fixed_step_cycles"]
    assert fixed["min"] <= fixed["median"] <= fixed["max"] == max(fixed["recorded"]["max"], fixed["searched"]["max"])
    # asleep is part of what the ticks leave (the main loop and other interrupts take the rest)
    for numeric in ("float", "fixed"):
        idle = out["avr"]["idle_fraction"][numeric]["1000Hz"]
        assert 0 <= idle["idle_fraction_min"] <= idle["idle_fraction"] < idle["idle_fraction_ticks"] < 1
        # the firmware's own longest period (COUNTERS) is the emulator's, to the cycle
        assert idle["period_cycles_max_counted"] == idle["period_cycles_max"]
    # the firmware's own count over 10 s of closed loop at Ts = 2 ms: one figure per step
    avr = out["avr"]
    assert avr["float_step_cycles_closed_loop_steps"] == 5001
    assert avr["float_step_cycles_min"] <= avr["float_step_cycles_closed_loop_mean"] <= \
        avr["float_step_cycles_closed_loop"]
    # the same loop in the fixed-point firmware: kappa_step_q's count is the fixed bench's plus
    # its call site (tests/test_firmware_fixed.py), whatever the operands
    assert avr["fixed_step_cycles_closed_loop_steps"] == 5001
    assert avr["fixed_step_cycles_min"] <= avr["fixed_step_cycles_closed_loop"] <= avr["fixed_step_cycles"]["max"] + 12
    assert avr["fixed_to_float_closed_loop"] == round(avr["fixed_step_cycles_closed_loop"]
                                                      / avr["float_step_cycles_closed_loop"], 4)
    # the human-readable form of the same result (kappa bench without --json)
    from kappa.host.commands.bench import print_summary

    print_summary(out)
    text = capsys.readouterr().out
    assert f"float step, loop  {avr['float_step_cycles_closed_loop']:6d} cycles max" in text
    assert f"fixed step, loop  {avr['fixed_step_cycles_closed_loop']:6d} cycles max" in text
    assert "nmpc: skipped: --no-nmpc" in text
    # the generated assembly step, side by side with avr-gcc's code for the C step
    assert avr["fixed_avr_step"].startswith("AVR assembly") and avr["fixed_c_step_vs_model_mismatches"] == 0
    assert avr["fixed_asm_to_c_step"] == round(avr["fixed_step_cycles"]["max"] / avr["fixed_step_cycles_c_step"], 4) < 1
    assert f"the C step compiled by avr-gcc takes {avr['fixed_step_cycles_c_step']} cycles max" in text
    assert f"looser torque budget (formats only; |u - u_real| <= {avr['fixed_u_bound_default_at_loose_budget']:.3g}" \
        f" N m at the defaults) {avr['fixed_step_cycles_at_loose_budget']} cycles" in text
    # the whole control period at the fastest sample time, in both firmwares: it fits, and it is
    # more than the step (the rest of the period's work is the same in both)
    for numeric in ("float", "fixed"):
        assert avr[f"{numeric}_period_overruns"] == 0
        assert avr[f"{numeric}_step_cycles_closed_loop"] < avr[f"{numeric}_period_cycles_max"] < \
            avr["period_cycles_available"] == 16000
    assert f"control period    {avr['float_period_cycles_max']:6d} cycles max float" in text
