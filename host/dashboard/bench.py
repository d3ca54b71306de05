"""The dashboard's benchmark (`kappa bench --json`: dashboard.set_to_visible_ms).

The time from a slider change on the page to the value the board applied shown on the page:
`kappa dashboard --port sim --plant --http 0` (the command as a user runs it, the emulated board
in real time with its plant), one headless Chromium on it, and CHANGES slider changes of
prediction_time between two values. The page times each itself (`window.kappa.setLatencies`):
from the slider's change event, through the POST, the board's PARAM_SET and its answer, to the
animation frame after the applied value was written into the page. A benchmark, not a test:
wall-clock times on a shared machine are reported, never asserted.
"""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from kappa.host.dashboard import browser

CHANGES = 50
VALUES = (0.15, 0.25)            # prediction_time [s], both inside its bounds, alternated
TARGET_MEDIAN_MS = 200.0         # issue #28's target on the emulated board
START_TIMEOUT_S = 120.0


def set_to_visible_benchmark(changes: int = CHANGES) -> dict:
    """{"set_to_visible_ms": {"median", "max", "min", "changes", ...}} or {"skipped": reason}."""
    why = browser.missing()
    if why:
        return {"skipped": why}
    from kappa.host import emulator

    missing = emulator.missing_tools()
    if missing:
        return {"skipped": f"missing {', '.join(missing)}; install with: {emulator.APT_HINT}"}
    with tempfile.TemporaryDirectory(prefix="kappa-dashboard-bench-") as tmp:
        proc = subprocess.Popen([sys.executable, "-m", "kappa.host.cli", "dashboard", "--port", "sim", "--plant",
                                 "--http", "0", "--eeprom", str(Path(tmp) / "eeprom.bin"), "--record-dir", tmp,
                                 "--duration", "600"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = proc.stdout.readline()
            match = re.search(r"open (http://\S+/\?token=\S+)", line)
            if not match:
                return {"skipped": f"kappa dashboard did not start: {(line + proc.stderr.read()).strip()[-300:]}"}
            return {"set_to_visible_ms": _measure(match.group(1), changes)}
        finally:
            proc.terminate()
            try:
                proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()


def _measure(url: str, changes: int) -> dict:
    with browser.chromium(log_console=False) as driver:
        driver.get(url)
        browser.wait_for(driver, "window.kappa && window.kappa.stats.connected && window.kappa.params.prediction_time",
                         START_TIMEOUT_S)
        records, answers = [], []        # to the value shown; to the POST's answer (the rest is the page's drawing)
        for i in range(changes):
            value = VALUES[i % 2]
            n = driver.execute_script("return window.kappa.setLatencies.length")
            driver.execute_script(
                "const s = document.getElementById('slider-' + arguments[0]); s.value = arguments[1];"
                "s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));", "prediction_time", value)
            browser.wait_for(driver, f"window.kappa.setLatencies.length > {n}", 30, poll_s=0.01)
            record = driver.execute_script("return window.kappa.setLatencies[arguments[0]]", n)
            shown = driver.find_element("id", "applied-prediction_time").text
            if not record["ok"] or abs(record["applied"] - value) > 1e-6 or shown != f"applied: {value:g} s":
                raise RuntimeError(f"change {i}: the page shows {shown!r} after {record}")
            records.append(record["ms"])
            answers.append(record["answerMs"])
    return {"median": round(statistics.median(records), 1), "max": round(max(records), 1),
            "min": round(min(records), 1), "changes": len(records), "parameter": "prediction_time",
            "answer_median": round(statistics.median(answers), 1), "answer_max": round(max(answers), 1),
            "target_median_ms": TARGET_MEDIAN_MS, "target_met": statistics.median(records) < TARGET_MEDIAN_MS}
