"""Shared by the console's benchmark and screenshot scripts: headless Chromium, ``tendonlab``
subprocesses that say where they serve, and JavaScript that reads and drives the console page."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

#: ``setNumber(label, value)``: types ``value`` into the number box of the slider ``label``, as a viewer would.
SET_NUMBER = """
function setNumber(label, value) {
  const l = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === label);
  let row = l; let input = null;
  while (row && !(input = row.querySelector('input[type=text]'))) row = row.parentElement;
  const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
  setter.call(input, value);
  input.dispatchEvent(new Event('input', {bubbles: true}));
}
"""

#: The page's readout element (the Markdown holding "tip [mm]:") and its tip, as JS functions.
READOUT = """
function readout() {
  return [...document.querySelectorAll('p')].find(p => p.textContent.startsWith('tip [mm]:') || p.textContent.startsWith('tip: '));
}
function tipOf(text) {
  const m = /tip \\[mm\\]: ([-0-9.]+), ([-0-9.]+), ([-0-9.]+)/.exec(text || '');
  return m ? [parseFloat(m[1]), parseFloat(m[2]), parseFloat(m[3])] : null;
}
"""


def chromium(width: int = 1280, height: int = 800):
    """A headless Chromium WebDriver (Debian's chromium and chromium-driver)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    binary, driver = shutil.which("chromium") or shutil.which("chromium-browser"), shutil.which("chromedriver")
    if binary is None or driver is None:
        sys.exit("needs Debian's chromium and chromium-driver: apt-get install -y chromium chromium-driver")
    options = Options()
    options.binary_location = binary
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--window-size={width},{height}"):
        options.add_argument(arg)
    return webdriver.Chrome(options=options, service=Service(driver))


def tendonlab(args: list[str], ready: Path, *, timeout: float = 120.0) -> tuple[subprocess.Popen, dict, float]:
    """Start ``python -m tendonlab ARGS --ready-file READY`` (this checkout's src first on the
    path); wait for its ready file: ``(process, its JSON, seconds until it was written)``."""
    if ready.exists():
        ready.unlink()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    started = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "tendonlab", *args, "--ready-file", str(ready)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() - started > timeout:
            proc.kill()
            sys.exit(f"tendonlab {' '.join(args)} did not start (exit code {proc.poll()})")
        time.sleep(0.02)
    return proc, json.loads(ready.read_text()), time.monotonic() - started


def stop(proc: subprocess.Popen) -> None:
    """Terminate a process started by :func:`tendonlab` and wait for it."""
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


def until(what: str, condition, timeout: float = 120.0):
    """Poll ``condition()`` until it is truthy (returned), or exit naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    sys.exit(f"the page never {what} within {timeout:g} s")


def page_text(driver) -> str:
    """The visible text of the page."""
    return driver.find_element("tag name", "body").text


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine() -> str:
    """CPU model, core count and memory of this machine."""
    model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")), "unknown CPU")
    mem = next((int(line.split()[1]) for line in Path("/proc/meminfo").read_text().splitlines() if line.startswith("MemTotal")), 0)
    return f"{os.cpu_count()} cores {model}, {mem / 2**20:.0f} GiB"
