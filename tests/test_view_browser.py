"""The console in a real browser: ``tendonlab view --robot sim:structure1`` opened in headless
Chromium through Selenium. The page connects, the scene draws the backbone, a slider moves the
robot (the server logs the command it sent), and Home homes it. Two windows on one console see
the same state, and only the one holding control commands: the other's commands are refused
until it presses Take control.

Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them); without them the
test skips, unless ``TENDONLAB_REQUIRE_BROWSER=1`` (set by ``.ci/run``), where it fails. The
browser and server helpers are the console benchmarks' (``benchmarks/_browser.py``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser", reason="the console needs the optional extra tendonlab[view]")

# benchmarks/_browser.py, shared with the console's benchmarks (loaded by path: benchmarks/ is not a package)
_spec = importlib.util.spec_from_file_location("_browser", Path(__file__).resolve().parents[1] / "benchmarks" / "_browser.py")
_browser = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_browser)

REQUIRED = os.environ.get("TENDONLAB_REQUIRE_BROWSER") == "1"
BACKBONE = np.array([40, 90, 200])  # tendonlab.view.scene.BACKBONE_COLOUR
TIP = _browser.READOUT + "const r = readout(); return r ? tipOf(r.textContent) : null;"
NUMBER = _browser.SET_NUMBER + "return numberOf(arguments[0]);"
VIEWER = re.compile(r"(You hold control|Watching) \(viewer (\d+)\)")


@contextlib.contextmanager
def _console(tmp_path: Path, *args: str):
    """``tendonlab view --robot sim:structure1 ARGS`` in its own process: ``(url, log, process)``,
    ``log`` a :class:`_browser.Log` of its stdout."""
    proc, info, _ = _browser.tendonlab(["view", "--robot", "sim:structure1", "--port", "0", "--duration", "180", *args],
                                       tmp_path / "ready.json", log=True)
    try:
        yield info["url"], _browser.Log(proc), proc
    finally:
        _browser.stop(proc)


@contextlib.contextmanager
def _chromium(width: int, height: int):
    """Headless Chromium (skipped without one, failed with ``TENDONLAB_REQUIRE_BROWSER=1``)."""
    why = _browser.missing_browser()
    if why and REQUIRED:
        pytest.fail(why + "; TENDONLAB_REQUIRE_BROWSER=1 says this run must have one")
    if why:
        pytest.skip(why)
    driver = _browser.chromium(width, height)
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture
def served(tmp_path):
    with _console(tmp_path) as served:
        yield served


@pytest.fixture
def browser():
    with _chromium(1000, 700) as driver:
        yield driver


def _until(what: str, condition, timeout: float = 90.0):
    return _browser.until(what, condition, timeout)


def _backbone_pixels(driver) -> int:
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"), dtype=int)
    scene = image[:, : int(image.shape[1] * 0.6)]  # left of the panel
    return int((np.abs(scene - BACKBONE).max(axis=2) < 45).sum())


def _set_number(driver, label: str, value: str) -> str:
    return driver.execute_script(_browser.SET_NUMBER + "return setNumber(arguments[0], arguments[1]);", label, value)


def _in(driver, window: str):
    """``driver`` switched to ``window`` (a window handle)."""
    driver.switch_to.window(window)
    return driver


def _tip(driver, window: str) -> np.ndarray | None:
    """The tip (mm) the readout of ``window`` shows, or None."""
    tip = _in(driver, window).execute_script(TIP)
    return None if tip is None else np.asarray(tip, dtype=float)


def _viewer(driver, window: str) -> tuple[bool, int] | None:
    """``(holds control, viewer id)`` as ``window``'s own note says, or None before it shows."""
    m = VIEWER.search(_browser.page_text(_in(driver, window)))
    return None if m is None else (m.group(1) == "You hold control", int(m.group(2)))


def _cable(driver, window: str, label: str) -> float | None:
    value = _in(driver, window).execute_script(NUMBER, label)
    return None if value in (None, "") else float(value)


def _moves_by(log, viewer: int) -> list[str]:
    """The commands the server logged as sent to the robot for ``viewer``."""
    log.drain()
    return [line for line in log.lines if re.match(rf"console: (move|home) .* by viewer {viewer}$", line)]


def test_the_page_connects_draws_and_drives_the_robot(served, browser):
    url, log, _ = served
    browser.get(url)
    _until("said the viewer holds control", lambda: "You hold control" in _browser.page_text(browser))
    _until("showed a live tip", lambda: "tip [mm]:" in _browser.page_text(browser))
    assert _until("drew the backbone", lambda: _backbone_pixels(browser) > 200)
    assert _set_number(browser, "cable 1", "5") == "5"
    line = log.wait_for("console: move")
    assert re.fullmatch(r"console: move \[5\.000, 0\.000, 0\.000\] mm by viewer \d+", line), line
    home = _until("showed Home", lambda: browser.find_elements("xpath", "//button[normalize-space(.)='Home']"))
    home[0].click()
    line = log.wait_for("console: home")
    assert re.fullmatch(r"console: home \[0\.000, 0\.000, 0\.000\] mm by viewer \d+", line), line


def test_two_windows_see_one_state_and_only_the_one_in_control_commands(tmp_path):
    # Two pages drawn by software WebGL on a shared CPU: smaller windows and fewer updates per second.
    with _chromium(800, 600) as browser, _console(tmp_path, "--rate", "10") as (url, log, proc):
        _two_windows(browser, url, log, proc)


def _two_windows(browser, url: str, log, proc) -> None:
    a = browser.current_window_handle
    browser.get(url)
    held, id_a = _until("said window A holds control", lambda: _viewer(browser, a))
    assert held
    browser.switch_to.new_window("window")
    b = browser.current_window_handle
    browser.get(url)
    held, id_b = _until("said window B watches", lambda: _viewer(browser, b))
    assert not held and id_b != id_a
    assert f"viewer {id_a} holds control" in _browser.page_text(_in(browser, b))

    def same_tip():
        tip_a, tip_b = _tip(browser, a), _tip(browser, b)
        return tip_a is not None and tip_b is not None and np.linalg.norm(tip_a - tip_b) < 1.0 and (tip_a,)

    (start,) = _until("showed the same tip in both windows", same_tip)

    # A holds control: its slider moves the robot, and B's readout and slider follow.
    assert _set_number(_in(browser, a), "cable 1", "5") == "5"
    assert re.fullmatch(rf"console: move \[5\.000, 0\.000, 0\.000\] mm by viewer {id_a}", log.wait_for("console: move"))
    (moved,) = _until("moved the tip in window B", lambda: (t := _tip(browser, b)) is not None and np.linalg.norm(t - start) > 2.0 and (t,))
    assert np.linalg.norm(_tip(browser, a) - moved) < 1.0
    _until("showed A's cable 1 in window B", lambda: _cable(browser, b, "cable 1") == 5.0)

    # B watches: its slider and its Home are refused, nothing reaches the robot, both sliders go back to the command.
    _set_number(_in(browser, b), "cable 1", "8")
    refusal = log.wait_for(f"refused (viewer {id_b})")
    assert f"viewer {id_b} does not hold control (viewer {id_a} does)" in refusal, refusal
    _until("showed window B the refusal", lambda: "does not hold control" in _browser.page_text(_in(browser, b)))
    _until("set window B's cable 1 back to the command", lambda: _cable(browser, b, "cable 1") == 5.0)
    _until("kept window A's cable 1 at the command", lambda: _cable(browser, a, "cable 1") == 5.0)
    _in(browser, b).find_element("xpath", "//button[normalize-space(.)='Home']").click()
    assert f"viewer {id_b} does not hold control" in log.wait_for(f"refused (viewer {id_b})")
    assert np.linalg.norm(_tip(browser, b) - moved) < 1.0
    assert _moves_by(log, id_b) == []

    # B takes control: now B's command reaches the robot and A's is refused.
    _in(browser, b).find_element("xpath", "//button[normalize-space(.)='Take control']").click()
    log.wait_for(f"console: viewer {id_b} holds control")
    _until("told window B it holds control", lambda: _viewer(browser, b) == (True, id_b))
    _until("told window A it watches", lambda: _viewer(browser, a) == (False, id_a))
    assert f"viewer {id_b} holds control" in _browser.page_text(_in(browser, a))
    _set_number(_in(browser, b), "cable 2", "4")
    assert re.fullmatch(rf"console: move \[5\.000, 4\.000, 0\.000\] mm by viewer {id_b}", log.wait_for("console: move"))
    _until("moved the tip in window A", lambda: np.linalg.norm(_tip(browser, a) - moved) > 2.0)
    _until("showed B's cable 2 in window A", lambda: _cable(browser, a, "cable 2") == 4.0)
    _set_number(_in(browser, a), "cable 1", "0")
    refusal = log.wait_for(f"refused (viewer {id_a})")
    assert f"viewer {id_a} does not hold control (viewer {id_b} does)" in refusal, refusal
    _until("set window A's cable 1 back to the command", lambda: _cable(browser, a, "cable 1") == 5.0)
    assert len(_moves_by(log, id_a)) == 1

    # What the robot received, as the server counts it when it stops: A's move and B's move.
    _browser.stop(proc)
    assert log.wait_for("commands sent") == "view: 2 commands sent, 3 refused"


def test_a_page_of_another_origin_cannot_connect_even_knowing_the_secret(served, browser):
    """The probe: a page served from another loopback address opened the console's websocket and
    took control. Now its websocket is refused (403), even with the secret path, and nothing moves."""
    import http.server
    import threading

    import viser

    url, log, _ = served
    ws_url = url.replace("http://", "ws://").rstrip("/")
    page = (f"<html><body><script>const ws = new WebSocket({ws_url!r}, ['viser-v{viser.__version__}']);"
            "ws.onopen = () => { document.title = 'open'; };"
            "ws.onclose = () => { if (document.title !== 'open') document.title = 'refused'; };</script></body></html>")

    class Evil(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            body = page.encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    evil = http.server.ThreadingHTTPServer(("127.0.0.2", 0), Evil)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        browser.get(f"http://127.0.0.2:{evil.server_address[1]}/")
        assert _until("closed the foreign websocket", lambda: browser.title in ("open", "refused")) and browser.title == "refused"
        browser.get(url)  # the console's own page, in the same browser, still connects
        _until("said the viewer holds control", lambda: "You hold control" in _browser.page_text(browser))
    finally:
        evil.shutdown()
    assert not _moves_by(log, 0) and not [line for line in log.lines if line.startswith("console: move")]
