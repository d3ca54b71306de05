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
    from kappa.host.dashboard import browser

    if browser.missing():                            # the one line saying why, and the demo went on
        assert f"No dashboard screenshot: {browser.missing()}." in text
    else:
        assert "![the dashboard, armed](dashboard.png)" in text and (out / "dashboard.png").stat().st_size > 20_000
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


@pytest.mark.slow
def test_the_demo_screenshots_the_armed_dashboard(tmp_path):
    """The demo's dashboard step on its own emulated board and plant: a real PNG (signature,
    IHDR) of the page's size in device pixels, taken after the page said ARMED with at least
    two board seconds of armed data on its plots; the report shows it as an image."""
    import struct

    from kappa.host import demo, firmware
    from kappa.host.dashboard import browser

    if browser.missing():
        shot = demo.dashboard_screenshot(tmp_path, firmware.build())
        assert shot.png is None and shot.skipped == browser.missing()
        pytest.skip(f"no browser: {browser.missing()}")
    shot = demo.dashboard_screenshot(tmp_path, firmware.build())
    assert shot.png == tmp_path / demo.DASHBOARD_PNG
    assert shot.armed_text == "ARMED" and shot.armed_board_s >= demo.DASHBOARD_ARMED_S
    data = shot.png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == shot.viewport and width >= 800 and height >= 600
    assert len(data) > 20_000          # a drawn page, not a blank one (a blank 1400x1100 PNG is a few kB)
    assert shot.report_line() == "![the dashboard, armed](dashboard.png)"


def test_without_a_browser_the_demo_says_so_in_one_line_and_goes_on(tmp_path, monkeypatch):
    from kappa.host import demo
    from kappa.host.dashboard import browser

    monkeypatch.setattr(browser, "missing", lambda: "no chromedriver (apt-get install -y chromium chromium-driver)")
    shot = demo.dashboard_screenshot(tmp_path, build=None)          # returns before it needs the firmware
    assert shot.png is None and list(tmp_path.iterdir()) == []
    assert shot.report_line() == ("No dashboard screenshot: no chromedriver"
                                  " (apt-get install -y chromium chromium-driver).")
