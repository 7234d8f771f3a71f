"""A real headless Chromium for the watch page's tests (Debian's chromium and
chromium-driver, driven by selenium over WebDriver): what a viewer's browser makes of
the page, its DOM and its pixels. Skips, saying why, where there is no browser."""
from __future__ import annotations

import shutil
import subprocess
import tempfile
import time

import pytest

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1400,1100")
DRIVER_PATHS = ("/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver")
BROWSER_PATHS = ("/usr/bin/chromium", "/usr/lib/chromium/chromium")


def _first(paths) -> str | None:
    for p in paths:
        if shutil.which(p):
            return p
    return None


@pytest.fixture
def browser():
    """A fresh headless Chromium with its own profile, closed at the end."""
    webdriver = pytest.importorskip(
        "selenium.webdriver", reason="selenium is not installed (pip install -e '.[test]')")
    driver_path, browser_path = _first(DRIVER_PATHS), _first(BROWSER_PATHS)
    if driver_path is None or browser_path is None:
        pytest.skip("no headless browser here: the watch page's tests need Debian's chromium "
                    "and chromium-driver (apt-get install chromium chromium-driver; .ci/run "
                    "installs them)")
    from selenium.webdriver.chrome.service import Service
    profile = tempfile.mkdtemp(prefix="watch-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = browser_path
    for f in CHROMIUM_FLAGS:
        opts.add_argument(f)
    opts.add_argument(f"--user-data-dir={profile}")
    drv = webdriver.Chrome(service=Service(driver_path), options=opts)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def wait_js(drv, script: str, timeout_s: float, what: str):
    """Run ``script`` (a JS expression's ``return``) until it gives a truthy value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = drv.execute_script(script)
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what} "
                                 f"(last value {value!r})")
        time.sleep(0.05)


def stop(*procs: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM the processes still running (the watch commands stop on it and exit 0),
    SIGKILL any that do not end within grace_s."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
