"""Headless Chromium for the viewer's tests, its frame-rate benchmark and its screenshots.

Debian's ``chromium`` driven by its own ``chromium-driver`` through ``selenium`` (the ``test``
extra): the system browser and a driver of the very same build, so nothing is downloaded (the
flags keep Chromium off the network it would otherwise reach for at every start). Missing
pieces are one :class:`BrowserMissing` line saying what to install.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from typing import Any

__all__ = ["BrowserMissing", "chromium_paths", "headless_chromium", "wait_ready"]

#: Where Debian's packages put them (``apt-get install chromium chromium-driver``).
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
_FLAGS = (
    "--headless=new",
    "--no-sandbox",  # root in a container has no user namespace for the sandbox
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--hide-scrollbars",
    # A headless window can pass for hidden or occluded on a busy host, and Chromium then stops
    # a page's animation frames: the viewer's play and frame timer need them.
    "--disable-backgrounding-occluded-windows",
    "--disable-renderer-backgrounding",
    "--disable-background-timer-throttling",
)


class BrowserMissing(RuntimeError):
    """Chromium, its driver or selenium is not installed: one line saying what to install."""


def chromium_paths() -> tuple[str, str]:
    """``(chromium, chromedriver)``: Debian's, else the first on PATH; :class:`BrowserMissing`
    when either is missing."""
    found = []
    for path, name in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromedriver")):
        where = path if shutil.which(path) else shutil.which(name)
        if where is None:
            raise BrowserMissing(
                f"{name} is not installed: apt-get install chromium chromium-driver "
                "(.ci/run installs them)"
            )
        found.append(where)
    return found[0], found[1]


@contextlib.contextmanager
def headless_chromium(width: int = 1220, height: int = 1000) -> Iterator[Any]:
    """A selenium ``WebDriver`` of headless Chromium with a ``width × height`` window and a
    fresh profile, quit on exit."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise BrowserMissing("selenium is not installed: pip install 'anchorcov[test]'") from None
    browser, driver_path = chromium_paths()
    with tempfile.TemporaryDirectory(prefix="anchorcov-chromium-") as profile:
        options = Options()
        options.binary_location = browser
        for flag in (*_FLAGS, f"--window-size={width},{height}", f"--user-data-dir={profile}"):
            options.add_argument(flag)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        driver = webdriver.Chrome(service=Service(driver_path), options=options)
        try:
            driver.set_script_timeout(60)
            yield driver
        finally:
            driver.quit()


def wait_ready(driver: Any) -> dict[str, Any]:
    """Wait for the viewer page's first drawing (``anchorcovView.ready``); its state."""
    return driver.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "window.anchorcovView.ready.then((s) => done(s), (e) => done({error: String(e)}));"
    )
