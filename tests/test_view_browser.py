"""The console in a real browser: ``tendonlab view --robot sim:structure1`` opened in headless
Chromium through Selenium. The page connects, the scene draws the backbone, a slider moves the
robot (the server logs the command it sent), and Home homes it.

Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them); without them the
test skips, unless ``TENDONLAB_REQUIRE_BROWSER=1`` (set by ``.ci/run``), where it fails.
"""

from __future__ import annotations

import io
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser", reason="the console needs the optional extra tendonlab[view]")

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
REQUIRED = os.environ.get("TENDONLAB_REQUIRE_BROWSER") == "1"
BACKBONE = np.array([40, 90, 200])  # tendonlab.view.scene.BACKBONE_COLOUR


def _need_browser():
    missing = [name for name, path in (("chromium", CHROMIUM), ("chromedriver (chromium-driver)", DRIVER)) if path is None]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package (pip install selenium)")
    if missing:
        why = f"no browser to test the console page in: {', '.join(missing)} not found (apt-get install chromium chromium-driver)"
        if REQUIRED:
            pytest.fail(why + "; TENDONLAB_REQUIRE_BROWSER=1 says this run must have one")
        pytest.skip(why)


@pytest.fixture
def served(tmp_path):
    """``tendonlab view`` in its own process: ``(url, lines)``, ``lines`` a queue of its stdout."""
    ready = tmp_path / "ready.json"
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tendonlab", "view", "--robot", "sim:structure1", "--port", "0", "--duration", "180",
         "--ready-file", str(ready)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line.rstrip()) for line in proc.stdout], daemon=True).start()
    try:
        for _ in range(600):
            if ready.exists() or proc.poll() is not None:
                break
            time.sleep(0.1)
        assert ready.exists(), f"tendonlab view did not start (exit code {proc.poll()})"
        yield json.loads(ready.read_text())["url"], lines
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.fixture
def browser():
    _need_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1000,700"):
        options.add_argument(arg)
    driver = webdriver.Chrome(options=options, service=Service(DRIVER))
    yield driver
    driver.quit()


def _until(what: str, condition, timeout: float = 90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"the page never {what} within {timeout:g} s")


def _logged(lines: queue.Queue, text: str, timeout: float = 30.0) -> str:
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.2)
        except queue.Empty:
            continue
        seen.append(line)
        if text in line:
            return line
    raise AssertionError(f"the server never logged {text!r}; it logged {seen}")


def _backbone_pixels(driver) -> int:
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"), dtype=int)
    scene = image[:, : int(image.shape[1] * 0.6)]  # left of the panel
    return int((np.abs(scene - BACKBONE).max(axis=2) < 45).sum())


SET_NUMBER = """
const label = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === arguments[0]);
let row = label; let input = null;
while (row && !(input = row.querySelector('input[type=text]'))) row = row.parentElement;
const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
setter.call(input, arguments[1]);
input.dispatchEvent(new Event('input', {bubbles: true}));
return input.value;
"""


def test_the_page_connects_draws_and_drives_the_robot(served, browser):
    url, lines = served
    browser.get(url)
    _until("said the viewer holds control", lambda: "You hold control" in browser.find_element("tag name", "body").text)
    _until("showed a live tip", lambda: "tip [mm]:" in browser.find_element("tag name", "body").text)
    assert _until("drew the backbone", lambda: _backbone_pixels(browser) > 200)
    assert browser.execute_script(SET_NUMBER, "cable 1", "5") == "5"
    line = _logged(lines, "console: move")
    assert re.fullmatch(r"console: move \[5\.000, 0\.000, 0\.000\] mm by viewer \d+", line), line
    home = _until("showed Home", lambda: browser.find_elements("xpath", "//button[normalize-space(.)='Home']"))
    home[0].click()
    line = _logged(lines, "console: home")
    assert re.fullmatch(r"console: home \[0\.000, 0\.000, 0\.000\] mm by viewer \d+", line), line
