"""The main job in one call: the lever arm on the emulated UNO, end to end, into report/.

generate (the committed sources of the default spec) -> build the firmware -> start the
emulated board with the plant on its pins -> set the periodic path over the protocol, arm ->
capture telemetry -> the same experiment in software-in-the-loop and in the Python reference ->
a screenshot of `kappa dashboard` armed on its own emulated board and plant (headless Chromium) ->
report/: markdown, PNG plots, a metrics table, the capture files, and the paper's scenarios.

The experiment is fig. 13's setting: periodic path, arm lengths 20 % off the nominal model,
disturbance d = 0.3 sin(0.5 t), the HN3806 encoder (600 PPR, x4) read by the firmware's
interrupts, the torque through the firmware's PWM and the DC-motor model.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kappa.codegen import backends
from kappa.codegen.specs import load_spec
from kappa.host import firmware
from kappa.host.board import Board, load_manifest
from kappa.host.pins import PinPlant
from kappa.host.sil import SilController
from kappa.host.telemetry_capture import capture, capture_metadata
from kappa.host.telemetry_log import read_capture
from kappa.host.telemetry_plot import plot_capture
from kappa.sim import report as sim_report
from kappa.sim.disturbances import Sinusoid
from kappa.sim.kappa_controller import KappaController
from kappa.sim.metrics import run_metrics
from kappa.sim.plant import PlantModel, arm_length_error
from kappa.sim.plots import plot_runs
from kappa.sim.references import make_reference
from kappa.sim.scenarios import SCENARIOS, UNCERTAINTY, run_scenario
from kappa.sim.sensors import Encoder, SensorSuite
from kappa.sim.simulate import simulate

DURATION_S = 20.0  # two periods of the default periodic path
REFERENCE_MODE_PERIODIC = 2  # the board's on-board reference = sim.references.PeriodicMultiSine()
COUNTS_PER_REV = 4 * 600
DASHBOARD_PNG = "dashboard.png"
DASHBOARD_ARMED_S = 2.0        # board seconds of armed data on the plots before the screenshot
DASHBOARD_TIMEOUT_S = 60.0     # the bound of each wait of the screenshot step (page up, armed, data)


@dataclass
class BoardRun:
    """What the board experiment measured."""

    trace: object  # duck-typed Trace of the pin-level run (plant truth at the board's samples)
    capture: Path
    summary: dict[str, str]
    counters: dict
    hello: dict
    build: firmware.BuildResult
    step_cycles: np.ndarray


def _say(text: str) -> None:
    print(f"demo: {text}", file=sys.stderr, flush=True)


def run_board_experiment(out: Path, duration_s: float = DURATION_S, numeric: str = "float") -> BoardRun:
    spec = load_spec()
    manifest = load_manifest()
    build = firmware.build(numeric=numeric)
    _say(f"firmware built ({numeric} controller): {build.flash_bytes} B flash, {build.sram_bytes} B static SRAM")
    plant = PlantModel(spec, arm_length_error(spec, UNCERTAINTY))
    with PinPlant(spec, plant=plant, disturbance=Sinusoid()) as pins:
        with Board.open("sim", manifest, elf=build.elf, extra_args=pins.harness_args) as board:
            pins.start()
            hello = board.check(manifest)
            _say(f"emulated UNO says HELLO: spec {hello.spec_name}, firmware {hello.to_json()['firmware_version']}")
            board.param_set("heartbeat_timeout", 1.0)
            board.param_set("reference_mode", REFERENCE_MODE_PERIODIC)
            board.param_set("telemetry_decimation", 5)  # 100 Hz at the 500 Hz loop
            meta = capture_metadata(board, board.hello())
            meta["demo.plant"] = plant.describe()
            meta["demo.disturbance"] = Sinusoid().describe()
            path = out / "telemetry.mcap"
            _say(f"armed; capturing {duration_s:g} s of telemetry into {path}")
            summary = capture(board, path, None, meta, arm=True, until=lambda: pins.t >= duration_s)
            counters = board.counters()
        tr = pins.trace()
    cap = read_capture(path)
    trace = _pin_trace(tr, duration_s)
    return BoardRun(trace, path, summary, counters, hello.to_json(), build, cap.columns["step_cycles"])


def _pin_trace(tr: dict, duration_s: float):
    """The plant's truth from the pin-level run as a duck-typed Trace, on the board's 2 ms grid."""
    from types import SimpleNamespace

    keep = tr["t"] <= duration_s
    t = tr["t"][keep]
    r, rd, rdd = make_reference("periodic").evaluate(t)
    x1 = tr["x1"][keep]
    return SimpleNamespace(t=t, x1=x1, x2=tr["x2"][keep], r=r, error=x1 - r, u=tr["tau"][keep],
                           kappa=np.ones_like(t), reports_kappa=False, label="board (pins)",
                           wall_time_s=float("nan"))


@dataclass
class DashboardShot:
    """The screenshot step's outcome: the PNG and what the page showed, or why there is none."""

    png: Path | None = None
    armed_text: str = ""              # the page's armed indicator just before the shot
    viewport: tuple[int, int] = (0, 0)   # the page's size in device pixels (the PNG's size)
    armed_board_s: float = 0.0        # board seconds of armed data on the plots at the shot
    skipped: str = ""

    def report_line(self) -> str:
        if self.png is None:
            return f"No dashboard screenshot: {self.skipped}."
        return f"![the dashboard, armed]({self.png.name})"


def dashboard_screenshot(out: Path, build: firmware.BuildResult, duration_s: float = DASHBOARD_ARMED_S,
                         timeout_s: float = DASHBOARD_TIMEOUT_S) -> DashboardShot:
    """`kappa dashboard` on its own emulated board (the built firmware, in real time) and plant,
    one headless Chromium on it: arm on the page, wait until the plots hold `duration_s` of armed
    board time, screenshot into out/DASHBOARD_PNG, disarm, close. No browser: a reason, no PNG."""
    from kappa.host.dashboard import browser
    from kappa.host.dashboard.app import Dashboard

    why = browser.missing()
    if why:
        return DashboardShot(skipped=why)
    spec = load_spec()
    manifest = load_manifest()
    plant = PlantModel(spec, arm_length_error(spec, UNCERTAINTY))
    page_t = "window.kappa.data.t.length ? window.kappa.data.t[window.kappa.data.t.length - 1] : 0"
    with PinPlant(spec, plant=plant, disturbance=Sinusoid()) as pins:
        with Board.open("sim", manifest, elf=build.elf, extra_args=pins.harness_args, realtime=True) as board:
            pins.start()
            board.check(manifest)
            board.param_set("reference_mode", REFERENCE_MODE_PERIODIC)
            with Dashboard(board, port=0, record_dir=None) as dashboard, browser.chromium(log_console=False) as driver:
                driver.get(dashboard.url)
                browser.wait_for(driver, "window.kappa && window.kappa.stats.connected && window.kappa.plots.angle",
                                 timeout_s)
                driver.find_element("id", "arm").click()
                browser.wait_for(driver, "document.getElementById('armed-state').textContent === 'ARMED'", timeout_s)
                t_armed = driver.execute_script(f"return {page_t};")
                browser.wait_for(driver, f"({page_t}) >= {t_armed + duration_s}", timeout_s)
                driver.execute_script("window.scrollTo(0, 0)")
                armed_text = driver.find_element("id", "armed-state").text
                size = driver.execute_script("return [Math.round(window.innerWidth * window.devicePixelRatio),"
                                             " Math.round(window.innerHeight * window.devicePixelRatio)];")
                armed_s = driver.execute_script(f"return {page_t};") - t_armed
                png = out / DASHBOARD_PNG
                if not driver.save_screenshot(str(png)):
                    raise RuntimeError("chromium took no screenshot of the dashboard")
                driver.find_element("id", "disarm").click()
                browser.wait_for(driver, "document.getElementById('armed-state').textContent === 'disarmed'",
                                 timeout_s)
    return DashboardShot(png, armed_text, (int(size[0]), int(size[1])), float(armed_s))


def run_host_twins(duration_s: float = DURATION_S, numeric: str = "float") -> list:
    """The same experiment with the board's generated C on the host (SIL) and with the Python
    reference, same quantisation."""
    spec = load_spec()
    sil = SilController(spec, label=f"SIL (generated {backends.get(numeric).code_label})", numeric=numeric)
    runs = []
    for label, controller in ((sil.label, sil), ("Python reference", KappaController(spec, label="Python reference"))):
        plant = PlantModel(spec, arm_length_error(spec, UNCERTAINTY))
        runs.append(simulate(controller, plant, make_reference("periodic"), duration_s,
                             SensorSuite(Encoder(2 * math.pi / COUNTS_PER_REV)), Sinusoid(), label=label))
    return runs


def _metrics_rows(board: BoardRun, twins: list, limit: float) -> list[str]:
    lines = ["| run | RMS error [rad] | max error [rad] | peak torque [N m] | RMS torque [N m] |",
             "|---|---|---|---|---|"]
    bt = board.trace
    rms = float(np.sqrt(np.mean(bt.error**2)))
    lines.append(f"| {bt.label} | {rms:.4g} | {np.abs(bt.error).max():.4g} | {np.abs(bt.u).max():.4g} | "
                 f"{float(np.sqrt(np.mean(bt.u**2))):.4g} |")
    for tr in twins:
        m = run_metrics(tr, limit)
        lines.append(f"| {tr.label} | {m['rms_error_rad']:.4g} | {m['max_error_rad']:.4g} | "
                     f"{m['peak_torque_nm']:.4g} | {m['rms_torque_nm']:.4g} |")
    return lines


def write_report(out: Path, board: BoardRun, twins: list, paper: list, shot: DashboardShot | None = None) -> Path:
    spec = load_spec()
    limit = spec.tunable("torque_limit").default
    plot_capture(board.capture, out / "telemetry.png", limit, "the emulated UNO's telemetry (100 Hz)")
    plot_runs([board.trace, *twins], out / "comparison.png", limit,
              "periodic path, 20 % arm error + disturbance: board vs SIL vs Python")
    csv_path = out / "telemetry.csv"
    _mcap_to_csv(board.capture, csv_path)
    cycles = board.step_cycles[board.step_cycles > 0]
    paper_dir = out / "paper"
    sim_report.write_report(paper, paper_dir, limit)
    held = sum(c.holds for r in paper for c in r.claims)
    total = sum(len(r.claims) for r in paper)
    lines = [
        "# kappa demo: the lever arm on the emulated Arduino UNO",
        "",
        "The real firmware ELF runs on an ATmega328P emulated cycle by cycle (simavr). The lever arm",
        "(arm lengths 20 % off the controller's model, disturbance 0.3 sin(0.5 t)) is simulated on the",
        "host and closes the loop through the board's pins: PWM and direction out, quadrature encoder",
        "in (600 PPR, x4). Parameters and the periodic reference were set over the serial protocol;",
        "the telemetry below was captured over it.",
        "",
        "## Board",
        "",
        f"- firmware: {board.build.flash_bytes} B flash of 32768, {board.build.sram_bytes} B static SRAM of 2048",
        f"- HELLO: spec {board.hello['spec_name']} ({board.hello['spec_hash']}), firmware "
        f"{board.hello['firmware_version']}, controller by kappa-codegen {board.hello['generator_version']},"
        f" options {board.hello['options']} (ESO innovation limit {board.hello['innovation_limit_rad']} rad),"
        f" {board.hello['numeric']} arithmetic",
        f"- control step on the AVR: {int(cycles.min())}-{int(cycles.max())} cycles "
        f"(mean {cycles.mean():.0f}) of the 32000 in a 2 ms period",
        f"- loop overruns: {board.counters.get('overruns', 'n/a')}; telemetry: {board.summary['frames']} frames, "
        f"{board.summary['lost_frames']} lost in {board.summary['gaps']} gaps",
        "",
        "![telemetry](telemetry.png)",
        "",
        "## Board vs the generated C on the host vs the Python reference",
        "",
        "![comparison](comparison.png)",
        "",
        *_metrics_rows(board, twins, limit),
        "",
        "Capture files: [telemetry.mcap](telemetry.mcap) (Foxglove, PlotJuggler), "
        "[telemetry.csv](telemetry.csv).",
        "",
        "## The live dashboard",
        "",
        "`kappa dashboard` on another emulated board with the same plant, armed from the page in headless"
        f" Chromium, {DASHBOARD_ARMED_S:g} s of the periodic path on its plots:",
        "",
        (shot or DashboardShot(skipped="not taken")).report_line(),
        "",
        "## The paper's experiments in simulation",
        "",
        f"{held} of {total} claims of the paper hold as measured: see [paper/report.md](paper/report.md).",
        "",
    ]
    for result in paper:
        for c in result.claims:
            lines.append(f"- {result.name}: **{'holds' if c.holds else 'does NOT hold'}** ({c.window}): {c.text}")
    lines += [
        "",
        "## On your own",
        "",
        "- This board and plant, interactively: `kappa serve --plant --plant-scale r1=1.2 --plant-scale r2=1.2"
        " --plant-disturbance 0.3 0.5`, then, with `--port socket://127.0.0.1:5760`, `kappa param set"
        " reference_mode 2`, `kappa telemetry capture --arm --duration 20 --out run.mcap` and"
        " `kappa telemetry plot run.mcap`.",
        "- On your UNO: \"First run on the bench\" in `firmware/README.md`.",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _mcap_to_csv(mcap_path: Path, csv_path: Path) -> None:
    from kappa.host.telemetry_log import CaptureWriter

    cap = read_capture(mcap_path)
    writer = CaptureWriter(csv_path, cap.fields, cap.metadata)
    for i in range(len(cap)):
        writer.write(cap.columns["t_host_s"][i], int(cap.columns["seq"][i]),
                     {f: cap.columns[f][i] for f in cap.fields})
    writer.close(cap.summary)


def run_demo(out: Path, duration_s: float = DURATION_S, numeric: str = "float") -> Path:
    """The demo; numeric "fixed" runs the fixed-point controller on the board and in SIL."""
    out.mkdir(parents=True, exist_ok=True)
    board = run_board_experiment(out, duration_s, numeric)
    _say("running the same experiment in SIL and in the Python reference")
    twins = run_host_twins(duration_s, numeric)
    _say("a screenshot of the dashboard, armed, on its own emulated board")
    shot = dashboard_screenshot(out, board.build)
    _say(f"dashboard screenshot: {shot.png}" if shot.png else f"no dashboard screenshot: {shot.skipped}")
    _say("simulating the paper's scenarios")
    paper = [run_scenario(name, progress=True) for name in SCENARIOS]
    return write_report(out, board, twins, paper, shot)
