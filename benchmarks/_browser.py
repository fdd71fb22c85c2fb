"""Shared by the console's benchmark and screenshot scripts and its browser tests
(``tests/test_view_browser.py``): headless Chromium, ``tendonlab`` subprocesses that say where
they serve and what they log, and JavaScript that reads and drives the console page."""

from __future__ import annotations

import json
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

#: ``setNumber(label, value)``: types ``value`` into the number box of the slider ``label``, as a
#: viewer would; returns what the box then holds.
SET_NUMBER = """
function setNumber(label, value) {
  const l = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === label);
  let row = l; let input = null;
  while (row && !(input = row.querySelector('input[type=text]'))) row = row.parentElement;
  const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
  setter.call(input, value);
  input.dispatchEvent(new Event('input', {bubbles: true}));
  return input.value;
}
function numberOf(label) {
  const l = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === label);
  let row = l; let input = null;
  while (row && !(input = row.querySelector('input[type=text]'))) row = row.parentElement;
  return input ? input.value : null;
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


def missing_browser() -> str:
    """What is missing to open a page in headless Chromium, as one sentence; ``""`` when nothing is."""
    missing = [name for name, path in (("chromium", shutil.which("chromium") or shutil.which("chromium-browser")),
                                       ("chromedriver (chromium-driver)", shutil.which("chromedriver"))) if path is None]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package (pip install selenium)")
    if not missing:
        return ""
    return f"no browser to open the console page in: {', '.join(missing)} not found (apt-get install chromium chromium-driver)"


def chromium(width: int = 1280, height: int = 800):
    """A headless Chromium WebDriver (Debian's chromium and chromium-driver). Windows opened in it
    later (``driver.switch_to.new_window``) keep drawing while another one is in front."""
    missing = missing_browser()
    if missing:
        sys.exit(missing)
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = shutil.which("chromium") or shutil.which("chromium-browser")
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--window-size={width},{height}",
                "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                "--disable-backgrounding-occluded-windows"):
        options.add_argument(arg)
    return webdriver.Chrome(options=options, service=Service(shutil.which("chromedriver")))


def tendonlab(args: list[str], ready: Path, *, timeout: float = 120.0, log: bool = False) -> tuple[subprocess.Popen, dict, float]:
    """Start ``python -m tendonlab ARGS --ready-file READY`` (this checkout's src first on the
    path); wait for its ready file: ``(process, its JSON, seconds until it was written)``.
    ``log``: keep its standard output for :class:`Log` (else it is discarded)."""
    if ready.exists():
        ready.unlink()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    started = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "tendonlab", *args, "--ready-file", str(ready)],
                            stdout=subprocess.PIPE if log else subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            text=True, env=env)
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() - started > timeout:
            proc.kill()
            raise RuntimeError(f"tendonlab {' '.join(args)} did not start (exit code {proc.poll()})")
        time.sleep(0.02)
    return proc, json.loads(ready.read_text()), time.monotonic() - started


def stop(proc: subprocess.Popen) -> None:
    """Terminate a process started by :func:`tendonlab` and wait for it."""
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


class Log:
    """The standard output of a process started by :func:`tendonlab` with ``log=True``, line by
    line as it comes (read in a thread): :meth:`wait_for` a line, :attr:`lines` all so far."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._new: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, args=(proc.stdout,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self._new.put(line.rstrip("\n"))

    def wait_for(self, text: str, timeout: float = 30.0) -> str:
        """The first line not waited for before that contains ``text``; AssertionError (naming
        what was logged) after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        seen = []
        while time.monotonic() < deadline:
            try:
                line = self._new.get(timeout=0.1)
            except queue.Empty:
                continue
            self.lines.append(line)
            seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"the server never logged {text!r} within {timeout:g} s; it logged {seen}")

    def drain(self) -> list[str]:
        """Every line logged and not yet read (added to :attr:`lines`)."""
        new = []
        while True:
            try:
                new.append(self._new.get_nowait())
            except queue.Empty:
                self.lines.extend(new)
                return new


def until(what: str, condition, timeout: float = 120.0):
    """Poll ``condition()`` until it is truthy (returned); AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"the page never {what} within {timeout:g} s")


def page_text(driver) -> str:
    """The visible text of the page (its ``innerText``: read in the page, cheaper than WebDriver's ``.text``)."""
    return driver.execute_script("return document.body.innerText")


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
