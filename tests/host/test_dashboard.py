"""`kappa dashboard` in a real headless Chromium against the emulated board with its plant.

One `kappa dashboard --port sim --plant --http 0` (the command as a user runs it: the real
firmware ELF on simavr in real time, the lever arm on its pins) serves every test of this
module; each test opens its own Chromium (Debian's chromium and chromedriver, driven by
Selenium). Rates and delays are measured on the board's clock (telemetry t_ms): the emulated
board runs slower than real time on a loaded machine, and the page's rate is what the board's
time sees. Board values are read back from the board itself (GET /api/param/NAME is a
PARAM_GET), never from the page.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from kappa.codegen import protocol
from kappa.host.dashboard import browser

pytestmark = [pytest.mark.avr, pytest.mark.slow, pytest.mark.xdist_group("realtime")]  # see tests/conftest.py

TS_S = 0.002                  # the default sample_time: one control period
TELEMETRY_S = 0.01            # default telemetry_decimation 5 at Ts 2 ms: one frame every 10 ms of board time
needs_browser = pytest.mark.skipif(browser.missing() is not None, reason=f"no browser: {browser.missing()}")


class Dash:
    """The running `kappa dashboard` subprocess and a small HTTP client for its API."""

    def __init__(self, proc: subprocess.Popen, url: str, record_dir) -> None:
        self.proc, self.url, self.record_dir = proc, url, record_dir
        self.base, self.token = url.split("/?token=")
        self.origin = self.base

    def request(self, method: str, path: str, body: dict | None = None, token: str | None = "default",
                origin: str | None = "default", host: str | None = None) -> tuple[int, dict]:
        headers = {"Content-Type": "application/json"}
        if token is not None:
            headers["X-Kappa-Token"] = self.token if token == "default" else token
        if origin is not None:
            headers["Origin"] = self.origin if origin == "default" else origin
        if host is not None:
            headers["Host"] = host
        data = json.dumps(body).encode() if body is not None else (b"{}" if method == "POST" else None)
        req = urllib.request.Request(self.base + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"{}")

    def state(self) -> dict:
        status, body = self.request("GET", "/api/state", origin=None)
        assert status == 200, body
        return body

    def board_value(self, name: str) -> float:
        status, body = self.request("GET", f"/api/param/{name}", origin=None)
        assert status == 200 and body["ok"], body
        return body["value"]

    def wait_state(self, predicate, timeout_s: float = 30.0, what: str = "") -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            state = self.state()
            if predicate(state["status"]):
                return state
            if time.monotonic() > deadline:
                raise AssertionError(f"the board never got {what} within {timeout_s:g} s: {state['status']}")
            time.sleep(0.05)


@pytest.fixture(scope="module")
def dash(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dashboard")
    proc = subprocess.Popen([sys.executable, "-m", "kappa.host.cli", "dashboard", "--port", "sim", "--plant",
                             "--http", "0", "--eeprom", str(tmp / "eeprom.bin"), "--record-dir", str(tmp),
                             "--duration", "900"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    match = re.search(r"open (http://127\.0\.0\.1:\d+/\?token=\S+)", line)
    assert match, line + proc.stderr.read()
    d = Dash(proc, match.group(1), tmp)
    yield d
    proc.terminate()
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "kappa dashboard: stopped" in out


@pytest.fixture
def page(dash):
    """A fresh headless Chromium on the dashboard, the board disarmed and at its defaults after."""
    if dash.state()["status"]["faults"]:          # a test before failed with a fault latched: DISARM clears it
        dash.request("POST", "/api/disarm")
    with browser.chromium() as driver:
        driver.get(dash.url)
        browser.wait_for(driver, "window.kappa && window.kappa.stats.connected && window.kappa.plots.angle", 60)
        yield driver
    dash.wait_state(lambda s: s["pages"] == 0 and not s["armed"], what="the page closed, the board disarmed")


def arm(driver, dash) -> None:
    driver.find_element("id", "arm").click()
    dash.wait_state(lambda s: s["armed"], what="armed")


def set_on_page(driver, name: str, value: float, slider: bool = False) -> dict:
    """Change a parameter as a user does (slider moved, or a number typed and Enter), and wait
    for the page to show the board's answer; returns the page's latency record."""
    n = driver.execute_script("return window.kappa.setLatencies.length")
    if slider:
        driver.execute_script(
            "const s = document.getElementById('slider-' + arguments[0]); s.value = arguments[1];"
            "s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));", name, value)
    else:
        field = driver.find_element("id", f"input-{name}")
        if field.tag_name == "select":               # a mode: the options the parameter's doc names
            from selenium.webdriver.support.ui import Select

            Select(field).select_by_value(str(int(value)))
        else:
            field.clear()
            field.send_keys(f"{value}\n")
    browser.wait_for(driver, f"window.kappa.setLatencies.length > {n}", 30)
    return driver.execute_script("return window.kappa.setLatencies[arguments[0]]", n)


def board_rate(driver, seconds: float) -> dict:
    """Fresh plot draws per second of board time over `seconds` of wall time."""
    a = driver.execute_script("return Object.assign({}, window.kappa.stats)")
    time.sleep(seconds)
    b = driver.execute_script("return Object.assign({}, window.kappa.stats)")
    board_s = b["lastDrawnT"] - a["lastDrawnT"]
    return {"draws_per_board_s": (b["freshDraws"] - a["freshDraws"]) / board_s, "board_s": board_s,
            "updates": b["updates"] - a["updates"], "rows": b["rowsReceived"] - a["rowsReceived"]}


@needs_browser
def test_page_loads_without_console_errors_and_plots_at_20_hz_while_armed(dash, page):
    assert browser.console_errors(page) == []
    info = page.execute_script("return window.kappa.info")
    assert info["spec_name"] == "lever_arm" and info["numeric"] == "float"
    # every tunable of the manifest and every board parameter has a control, with its unit and bounds
    params = page.execute_script("return window.kappa.params")
    expected = [p.name for p in protocol.BOARD_PARAMS]
    assert set(expected) <= set(params) and {"prediction_time", "observer_eps", "torque_limit"} <= set(params)
    assert params["prediction_time"]["unit"] == "s" and params["prediction_time"]["max"] == 1.0
    assert "[0.02, 1] s" in page.find_element("id", "param-prediction_time").text
    arm(page, dash)
    page.execute_script("window.scrollTo(0, 0)")
    rate = board_rate(page, 4.0)
    # at least 20 plot updates with new data per second of the board's own time
    assert rate["draws_per_board_s"] >= 20.0, rate
    # and the rows themselves arrive at the telemetry rate (100 Hz of board time, none dropped for display)
    assert rate["rows"] / rate["board_s"] == pytest.approx(1 / TELEMETRY_S, rel=0.15), rate
    state = dash.state()["status"]
    assert state["telemetry_rate_hz"] == pytest.approx(100.0, rel=0.05)
    assert state["load"]["step_cycles"] > 0 and 0 < state["load"]["step_load"] < 1
    # arm and disarm: the page shows the board's armed bit (from its telemetry frames), both ways
    browser.wait_for(page, "document.getElementById('armed-state').textContent === 'ARMED'", 10)
    assert page.find_element("id", "arm").get_attribute("disabled") is not None
    page.find_element("id", "disarm").click()
    state = dash.wait_state(lambda s: not s["armed"], what="disarmed")
    browser.wait_for(page, "document.getElementById('armed-state').textContent === 'disarmed'", 10)
    assert page.find_element("id", "arm").get_attribute("disabled") is None
    off = state["status"]["armed_edges"][-1]
    assert not off["armed"] and not state["status"]["faults"]          # a disarm asked for, not a fault
    kinds = [e["kind"] for e in state["events"] if e["kind"] in ("arm", "disarm")]
    assert kinds[-2:] == ["arm", "disarm"], state["events"]
    assert browser.console_errors(page) == []


@needs_browser
def test_a_slider_changes_the_board_parameter_and_the_plotted_response(dash, page):
    # a harmonic reference of 1 rad at 1 Hz asks for up to about (2 pi)^2 / b = 0.9 N m
    for name, value in (("reference_mode", 1), ("reference_amplitude", 1.0), ("reference_frequency", 1.0)):
        assert set_on_page(page, name, value)["ok"]
    arm(page, dash)
    t_arm = [e for e in dash.state()["status"]["armed_edges"] if e["armed"]][-1]["t_ms"] / 1000.0
    dash.wait_state(lambda s: s["t_ms"] / 1000.0 > t_arm + 3.0, what="three board seconds armed")
    before = page.execute_script("return {t: window.kappa.data.t.slice(), u: window.kappa.data.u.slice(),"
                                 " e: window.kappa.data.e.slice()}")
    assert np.max(np.abs(before["u"])) > 0.5          # the default limit 0.98 lets the law use more than 0.3
    record = set_on_page(page, "torque_limit", 0.3, slider=True)
    assert record["ok"] and record["applied"] == pytest.approx(0.3, abs=1e-6)
    assert dash.board_value("torque_limit") == pytest.approx(0.3, abs=1e-6)       # PARAM_GET on the board
    assert page.find_element("id", "applied-torque_limit").text == "applied: 0.3 N m"
    t_set = dash.state()["status"]["t_ms"] / 1000.0                                 # board time after the answer
    dash.wait_state(lambda s: s["t_ms"] / 1000.0 > t_set + 2.0, what="two more board seconds")
    after = page.execute_script("return {t: window.kappa.data.t.slice(), u: window.kappa.data.u.slice(),"
                                " hi: window.kappa.data.limit_hi.slice(), e: window.kappa.data.e.slice()}")
    t, u = np.array(after["t"]), np.array(after["u"], dtype=float)
    late = t > t_set + 0.05            # frames computed after the board applied the new limit
    assert late.sum() > 100
    assert np.max(np.abs(u[late])) <= 0.3 + 1e-6                     # the plotted torque obeys the new limit
    assert np.max(np.abs(u[late])) > 0.29                             # and uses it: the law saturates there
    assert np.allclose(np.array(after["hi"], dtype=float)[late], 0.3, atol=1e-6)   # the plotted limit line
    # and the plotted tracking error grows: the arm can no longer follow the 1 Hz sine
    t_before = np.array(before["t"])
    e_before = np.array(before["e"], dtype=float)[(t_before > before["t"][-1] - 1.0) & (t_before > t_arm + 2.0)]
    assert len(e_before) > 50            # a settled second of tracking, armed, before the change
    e_after = np.array(after["e"], dtype=float)[t > t[-1] - 1.0]
    assert np.sqrt(np.mean(e_after**2)) > 2 * np.sqrt(np.mean(e_before**2)), (e_before, e_after)
    page.find_element("id", "disarm").click()
    dash.wait_state(lambda s: not s["armed"], what="disarmed")
    for name, value in (("torque_limit", 0.98), ("reference_mode", 0), ("reference_frequency", 0.2)):
        assert set_on_page(page, name, value)["ok"]


@needs_browser
def test_an_out_of_range_value_shows_the_reason_and_leaves_the_board_value(dash, page):
    held = dash.board_value("prediction_time")
    record = set_on_page(page, "prediction_time", 5)
    assert not record["ok"]
    reason = page.find_element("id", "reason-prediction_time").text
    assert "out_of_range" in reason and "keeps 0.2" in reason and "[0.02, 1] s" in reason
    assert page.find_element("id", "input-prediction_time").get_attribute("value") == "0.2"
    assert dash.board_value("prediction_time") == held == pytest.approx(0.2)
    # an int parameter refuses a fraction, with the board's reason
    record = set_on_page(page, "telemetry_decimation", 2.5)
    int_reason = page.find_element("id", "reason-telemetry_decimation").text   # the board's STATUS_NOT_WHOLE
    assert not record["ok"] and "not_whole" in int_reason and "must be a whole number" in int_reason
    assert dash.board_value("telemetry_decimation") == 5
    # the refusal is an event on the page
    events = dash.state()["events"]
    assert any(e["kind"] == "note" and e["name"] == "prediction_time" and "out_of_range" in e["text"] for e in events)
    assert browser.console_errors(page) == []


class _EvilSite(BaseHTTPRequestHandler):
    """Another site (another origin, http://127.0.0.1:OTHER) whose page tries to arm the motor."""

    target = ""
    token = ""

    def do_GET(self):  # noqa: N802
        body = f"""<!doctype html><title>evil</title><body>
<form id=f method=POST action="{self.target}/api/arm" enctype="text/plain">
<input name='{{"a":' value='1}}'></form>
<script>
window.results = [];
fetch("{self.target}/api/arm", {{method: "POST", headers: {{"Content-Type": "application/json",
  "X-Kappa-Token": "{self.token}"}}, body: "{{}}"}}).then(r => window.results.push("fetch " + r.status),
  e => window.results.push("fetch failed"));
fetch("{self.target}/api/arm", {{method: "POST", mode: "no-cors", body: "{{}}"}}).then(
  r => window.results.push("no-cors sent"), e => window.results.push("no-cors failed"));
const ws = new WebSocket("{self.target.replace('http', 'ws')}/ws?token={self.token}");
ws.onopen = () => window.results.push("ws open");
ws.onclose = () => window.results.push("ws closed");
setTimeout(() => document.getElementById("f").submit(), 1500);
</script>""".encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


@needs_browser
def test_state_changing_requests_need_the_token_and_the_origin(dash):
    before = dash.state()
    assert not before["status"]["armed"]
    arms_before = sum(e["kind"] == "arm" for e in before["events"])     # earlier tests of the module armed
    # no token, a wrong token, another Origin, no Origin, another Host: refused, and nothing armed
    for kwargs in ({"token": None}, {"token": "x" * 32}, {"origin": "http://evil.example"},
                   {"origin": "http://127.0.0.1:1"}, {"origin": None}):
        status, body = dash.request("POST", "/api/arm", **kwargs)
        assert status == 403 and not body["ok"], (kwargs, body)
    status, body = dash.request("POST", "/api/arm", host="evil.example:80")
    assert status == 421, body
    status, body = dash.request("POST", "/api/param", {"name": "torque_limit", "value": 0.1}, origin="http://evil.example")
    assert status == 403 and "Origin" in body["reason"]
    assert dash.request("GET", "/api/state", token=None, origin=None)[0] == 403       # reads need the token too
    # a page on another site, in the browser, with the token even: cannot arm, open the stream or set
    evil = ThreadingHTTPServer(("127.0.0.1", 0), _EvilSite)
    _EvilSite.target, _EvilSite.token = dash.base, dash.token
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        with browser.chromium() as driver:
            driver.get(f"http://127.0.0.1:{evil.server_address[1]}/")
            results = browser.wait_for(driver, "window.results && window.results.length >= 3 && window.results", 30)
            time.sleep(3.0)                      # the form post goes at 1.5 s
            results = driver.execute_script("return window.results") if "evil" in driver.title else results
    finally:
        evil.shutdown()
    assert "ws open" not in results, results
    assert "fetch 200" not in results, results
    state = dash.state()
    assert not state["status"]["armed"], state["status"]
    assert sum(e["kind"] == "arm" for e in state["events"]) == arms_before, state["events"]
    assert dash.board_value("torque_limit") == pytest.approx(0.98)
    # with both, the request goes through (the same call a page makes)
    status, body = dash.request("POST", "/api/param", {"name": "torque_limit", "value": 0.98})
    assert status == 200 and body["ok"]


@needs_browser
def test_closing_the_page_disarms_the_board_within_its_heartbeat_timeout(dash):
    timeout_s = dash.board_value("heartbeat_timeout")
    bound_ms = 1000 * (timeout_s + TS_S + 2 * TELEMETRY_S)   # + one period, + a frame on either side of the measurement
    # 1. the page closes: the board is disarmed (the server's DISARM, the heartbeat stopping)
    with browser.chromium() as driver:
        driver.get(dash.url)
        browser.wait_for(driver, "window.kappa && window.kappa.stats.connected", 60)
        arm(driver, dash)
        time.sleep(1.0)
    state = dash.wait_state(lambda s: not s["armed"], what="disarmed after the page closed")
    closed = [e for e in state["events"] if e["kind"] == "page" and "last page closed" in e["text"]][-1]
    off = [e for e in state["status"]["armed_edges"] if not e["armed"] and e["t_ms"] >= closed["t_ms"]][0]
    assert off["t_ms"] - closed["t_ms"] <= bound_ms, (closed, off)
    # 2. the page hangs (its script blocked for 3 s, the connection open): no life signs, no
    # heartbeats: the board disarms itself by its heartbeat timeout (fault_heartbeat)
    with browser.chromium() as driver:
        driver.get(dash.url)
        browser.wait_for(driver, "window.kappa && window.kappa.stats.connected", 60)
        arm(driver, dash)
        time.sleep(1.0)
        driver.execute_script("setTimeout(() => { const t = Date.now(); while (Date.now() - t < 4000) {} }, 0)")
        state = dash.wait_state(lambda s: not s["armed"], what="disarmed by its heartbeat timeout")
        assert "fault_heartbeat" in state["status"]["state_names"]
        assert state["status"]["pages"] == 1                  # the connection is still open: only the heartbeat stopped
        off = [e for e in state["status"]["armed_edges"] if not e["armed"]][-1]
        last_heartbeat_ms = off["last_relay_t_ms"]         # the last life sign relayed before the board disarmed
        waited = off["t_ms"] - last_heartbeat_ms
        # The board disarms once more than heartbeat_timeout / Ts periods passed since it last heard
        # a frame (firmware/src/control.c): timeout + one period after the heartbeat arrived. Seen
        # from here, add the first disarmed frame's lateness (under one telemetry period) and the
        # heartbeat's way to the board (at most the link's measured round trip, COUNTERS_REQUEST ->
        # COUNTERS, the last one before the board disarmed); the lower bound allows one telemetry
        # period for the board time estimate.
        rtt_ms = off["link_rtt_ms"]
        assert rtt_ms is not None and rtt_ms > 0, off
        print(f"hang: disarmed {waited:.1f} ms of board time after the last heartbeat (timeout"
              f" {1000 * timeout_s:g} ms, link round trip at most {rtt_ms:.1f} ms)")
        assert 1000 * (timeout_s - TELEMETRY_S) <= waited <= 1000 * (timeout_s + TS_S + TELEMETRY_S) + rtt_ms, \
            (last_heartbeat_ms, off, rtt_ms)
        browser.wait_for(driver, "window.kappa.stats.updates > 0 && window.kappa.status.faults.length > 0", 60)
        assert "fault_heartbeat" in driver.find_element("id", "banner-fault").text
        driver.find_element("id", "disarm").click()          # clears the latched fault
        dash.wait_state(lambda s: not s["faults"], what="the fault cleared")


@needs_browser
def test_a_recording_made_from_the_page_reads_back_with_telemetry_plot(dash, page, tmp_path):
    from kappa.host.telemetry_log import read_capture

    page.find_element("id", "rec-name").send_keys("from-the-page")
    page.find_element("id", "rec-start").click()
    dash.wait_state(lambda s: s["recording"] is not None, what="recording")
    arm(page, dash)
    t0 = dash.state()["status"]["t_ms"]
    dash.wait_state(lambda s: s["t_ms"] - t0 >= 2000, what="two board seconds armed")
    assert set_on_page(page, "prediction_time", 0.15)["ok"]
    page.find_element("id", "disarm").click()
    dash.wait_state(lambda s: not s["armed"], what="disarmed")
    page.find_element("id", "rec-stop").click()
    saved = browser.wait_for(page, "window.kappa.lastRecording", 30)
    path = dash.record_dir / "from-the-page.mcap"
    assert saved["file"] == str(path) and path.is_file()
    assert str(path) in page.find_element("id", "rec-status").text
    png = tmp_path / "plot.png"
    run = subprocess.run([sys.executable, "-m", "kappa.host.cli", "telemetry", "plot", str(path), "--out", str(png)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert png.stat().st_size > 10_000
    cap = read_capture(path)
    assert cap.complete and not cap.problems
    assert cap.metadata["capture.source"] == "kappa dashboard" and cap.metadata["param.prediction_time"]
    # every frame, not the display's: one per 10 ms of board time, none lost
    t_ms = cap.columns["t_ms"]
    assert len(cap) == saved["frames"] and saved["lost_frames"] == 0
    assert len(cap) == pytest.approx((t_ms[-1] - t_ms[0]) / (1000 * TELEMETRY_S) + 1, abs=1)
    kinds = [e["kind"] for e in cap.events]
    assert kinds.count("arm") == 1 and kinds.count("disarm") == 1
    param = [e for e in cap.events if e["kind"] == "param"]
    assert param and param[0]["name"] == "prediction_time" and param[0]["value"] == pytest.approx(0.15)
    assert dash.board_value("prediction_time") == pytest.approx(0.15)
    assert set_on_page(page, "prediction_time", 0.2)["ok"]
    assert np.all(np.abs(cap.columns["u"]) <= 0.98)
    # the same as CSV: what `kappa telemetry capture --out x.csv` writes, read by the same reader
    from selenium.webdriver.support.ui import Select

    Select(page.find_element("id", "rec-format")).select_by_value("csv")
    page.find_element("id", "rec-name").clear()
    page.find_element("id", "rec-name").send_keys("as-csv")
    page.execute_script("window.kappa.lastRecording = null")
    page.find_element("id", "rec-start").click()
    t0 = dash.wait_state(lambda s: s["recording"] is not None, what="recording")["status"]["t_ms"]
    dash.wait_state(lambda s: s["t_ms"] - t0 >= 1000, what="one board second")
    page.find_element("id", "rec-stop").click()
    saved = browser.wait_for(page, "window.kappa.lastRecording", 30)
    csv_path = dash.record_dir / "as-csv.csv"
    assert saved["file"] == str(csv_path)
    cap = read_capture(csv_path)
    assert cap.complete and not cap.problems and len(cap) == saved["frames"] >= 90
    t_ms = cap.columns["t_ms"]
    assert len(cap) == pytest.approx((t_ms[-1] - t_ms[0]) / (1000 * TELEMETRY_S) + 1, abs=1)


@needs_browser
def test_the_benchmark_sees_every_applied_value_on_the_page():
    """`kappa bench`'s dashboard section, short: each change's applied value is on the page
    (the benchmark checks it and raises otherwise); the times are reported, not asserted."""
    from kappa.host.dashboard.bench import set_to_visible_benchmark

    result = set_to_visible_benchmark(changes=6)["set_to_visible_ms"]
    assert result["changes"] == 6 and 0 < result["min"] <= result["median"] <= result["max"]
    print(f"set_to_visible_ms over 6 changes: median {result['median']} ms, max {result['max']} ms")
