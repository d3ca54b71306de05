"""Headless Chromium for the dashboard's tests and its benchmark.

Debian's `chromium` driven through its `chromedriver` with Selenium; nothing is downloaded
(Selenium is given both paths, so its driver manager never runs). The flags keep a headless
run off the network: no background networking, component updates, sync or QUIC, a fresh
profile in a temporary folder, and --no-sandbox for root (the user of this machine's CI).
"""

from __future__ import annotations

import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
CHROMEDRIVER_CANDIDATES = ("/usr/bin/chromedriver",)
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1400,1100")
APT_HINT = "apt-get install -y chromium chromium-driver"


def _first(paths: tuple[str, ...], name: str) -> str | None:
    for p in paths:
        if Path(p).exists():
            return p
    return shutil.which(name)


def missing() -> str | None:
    """Why no browser can be driven here (None: it can)."""
    if _first(CHROMIUM_CANDIDATES, "chromium") is None:
        return f"no chromium ({APT_HINT})"
    if _first(CHROMEDRIVER_CANDIDATES, "chromedriver") is None:
        return f"no chromedriver ({APT_HINT})"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "no selenium (pip install 'kappa[browser]')"
    return None


@contextmanager
def chromium(log_console: bool = True) -> Iterator[object]:
    """A Selenium WebDriver on a new headless Chromium with a fresh profile (closed after)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    why = missing()
    if why:
        raise RuntimeError(f"cannot start a browser: {why}")
    profile = tempfile.mkdtemp(prefix="kappa-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = _first(CHROMIUM_CANDIDATES, "chromium")
    for flag in FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={profile}")
    if log_console:
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = Service(executable_path=_first(CHROMEDRIVER_CANDIDATES, "chromedriver"))
    driver = webdriver.Chrome(options=options, service=service)
    try:
        yield driver
    finally:
        try:
            driver.quit()
        finally:
            shutil.rmtree(profile, ignore_errors=True)


def console_errors(driver) -> list[dict]:
    """The browser console's SEVERE entries since the last call."""
    return [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]


def wait_for(driver, script: str, timeout_s: float = 10.0, poll_s: float = 0.05):
    """Run `script` (a JS expression) until it is truthy; returns its value (TimeoutError if never)."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        value = driver.execute_script(f"return ({script});")
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"the page never had {script} within {timeout_s:g} s")
        time.sleep(poll_s)
