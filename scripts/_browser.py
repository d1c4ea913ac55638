"""Open a report page in headless Chromium with the network off: the harness of the browser tests
and of bench_report.py (Debian's chromium and chromium-driver, driven by selenium)."""

from __future__ import annotations

import contextlib
import shutil
import tempfile
import time
from pathlib import Path

#: Where Debian puts the browser and its driver (.ci/run installs them with apt-get).
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


def available() -> str | None:
    """Why the browser cannot run here (None if it can)."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[test]')"
    for path in (CHROMIUM, CHROMEDRIVER):
        if not Path(path).exists() and shutil.which(Path(path).name) is None:
            return f"{path} is missing (apt-get install chromium chromium-driver)"
    return None


@contextlib.contextmanager
def browser(width: int = 1400, height: int = 1000):
    """A headless Chromium (selenium WebDriver) with its console log kept and no network: every
    request to a host fails, so a page that needs one shows it."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="rhf-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--enable-unsafe-swiftshader", "--use-angle=swiftshader", f"--window-size={width},{height}",
                 f"--user-data-dir={profile}", "--host-resolver-rules=MAP * ~NOTFOUND"):  # fmt: skip
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver") or CHROMEDRIVER), options=opts)
    try:
        driver.execute_cdp_cmd("Network.enable", {})
        driver.execute_cdp_cmd(
            "Network.emulateNetworkConditions",
            {"offline": True, "latency": 0, "downloadThroughput": 0, "uploadThroughput": 0},
        )
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def open_report(driver, page, timeout: float = 60.0) -> dict:
    """Load ``page`` and wait for its first drawn frame.

    Returns:
        ``{"load_s": seconds from the request to the first drawn frame, "errors": console errors,
        "requests": resources the page asked any host for}``.
    """
    t0 = time.perf_counter()
    driver.get(Path(page).resolve().as_uri())
    while not driver.execute_script("return !!(window.rhfReport && window.rhfReport.ready)"):
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError(f"{page}: not drawn within {timeout} s; console: {console_errors(driver)}")
        time.sleep(0.05)
    load = time.perf_counter() - t0
    requests = driver.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name).filter(u => !u.startsWith('file:'))"
        " .filter(u => !u.startsWith('data:') && !u.startsWith('blob:'))"
    )
    return {"load_s": load, "errors": console_errors(driver), "requests": requests}


def console_errors(driver) -> list[str]:
    """The console's errors (and uncaught exceptions) so far."""
    return [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]
