"""`kappa demo` (what `make demo` runs) end to end, shortened: report, plots, capture, numbers."""

import subprocess
import sys

import numpy as np
import pytest

from kappa.host.telemetry_log import read_capture

pytestmark = pytest.mark.avr


def test_demo_writes_the_report(tmp_path):
    out = tmp_path / "report"
    run = subprocess.run([sys.executable, "-m", "kappa.host.cli", "demo", "--out", str(out), "--duration", "3"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert f"report written to {(out / 'report.md').resolve()}" in run.stdout
    text = (out / "report.md").read_text()
    assert "loop overruns: 0" in text and "0 lost in 0 gaps" in text
    for name in ("telemetry.png", "comparison.png", "paper/report.md", "paper/fig12.png"):
        assert (out / name).stat().st_size > 1000, name
    cap = read_capture(out / "telemetry.mcap")
    # the capture holds what the plots show: angle, reference, torque, kappa, at 100 Hz
    assert {"y", "r", "u", "kappa", "step_cycles"} <= set(cap.fields)
    assert len(cap) >= 290 and np.all(np.abs(cap.columns["u"]) <= 0.98)
    assert np.all((cap.columns["kappa"] >= 0) & (cap.columns["kappa"] <= 1))
    csv = read_capture(out / "telemetry.csv")
    np.testing.assert_array_equal(csv.columns["u"], cap.columns["u"])


def test_demo_runs_the_fixed_point_controller_on_the_board(tmp_path):
    """`kappa demo --numeric fixed`: HELLO says the board runs the fixed-point controller, its
    timed step (kappa_step_q alone) stays under a third of the float step's 3500-cycle target,
    no period is missed, and the torque stays within the limit."""
    out = tmp_path / "report"
    run = subprocess.run([sys.executable, "-m", "kappa.host.cli", "demo", "--out", str(out), "--duration", "2",
                          "--numeric", "fixed"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    text = (out / "report.md").read_text()
    assert "fixed arithmetic" in text and "SIL (generated fixed-point C)" in text
    assert "loop overruns: 0" in text
    cap = read_capture(out / "telemetry.mcap")
    assert len(cap) >= 190 and np.all(np.abs(cap.columns["u"]) <= 0.98)
    cycles = cap.columns["step_cycles"][cap.columns["step_cycles"] > 0]
    assert cycles.size and cycles.max() < 3500 / 3, (cycles.min(), cycles.max())
