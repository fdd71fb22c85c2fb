"""A lab's whole session on the virtual bench, from the command line only, timed step by step.

    python benchmarks/lab_session.py [--transport line|modbus|both] [--out docs/results-bench.md]

Each step is a ``tendonlab`` command in its own process, as a user would type it:

1. ``bench serve`` (line protocol over TCP, or Modbus TCP) with its NatNet stream;
2. ``collect --step 1`` through the bench and its tracker (331 poses);
3. ``calibrate`` and ``train supervised`` on the collected rows;
4. ``trajectory circle --data ... --on-surface``;
5. ``follow --robot bench:... --tracker natnet:... --feedback 3`` (the flagship);
6. the console, ``view --robot bench:...``, in headless Chromium: Follow pressed on the page,
   the follow done on the robot (skipped without Chromium unless the caller requires it);
7. ``view --replay`` of the follow run folder with the calibration: the tracker frame, the robot
   drawn;
8. ``reproduce --data`` on the collected set.

:func:`run_session` is what ``tests/test_lab_session.py`` runs; this script times it and writes
the table to the results page (between the markers it owns).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import importlib.util
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("_browser", ROOT / "benchmarks" / "_browser.py")
_browser = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_browser)

#: The markers around this script's table on the results page.
BEGIN, END = "<!-- lab_session:begin -->", "<!-- lab_session:end -->"
#: The bench transports, as ``bench serve`` flags.
TRANSPORTS = {"line": [], "modbus": ["--modbus-tcp"]}


def _tendonlab(args: list[str], cwd: Path, timeout: float = 600.0) -> tuple[dict | None, float]:
    """Run ``python -m tendonlab ARGS`` in ``cwd``: its ``--json`` output (or None) and its wall time (s).
    A non-zero exit raises, naming the command and what it printed."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "tendonlab", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"tendonlab {' '.join(args)} exited {done.returncode}: {done.stderr.strip()[-2000:]}")
    out = json.loads(done.stdout) if "--json" in args else None
    return out, seconds


@contextlib.contextmanager
def _served(args: list[str], ready: Path, log: bool = False):
    proc, info, seconds = _browser.tendonlab(args, ready, log=log)
    try:
        yield proc, info, seconds
    finally:
        _browser.stop(proc)


def _console_follow(work: Path, robot: str, tracker: str, timeout: float) -> dict:
    """The console of the bench in headless Chromium: press Follow, wait for the follow to be
    done on the page and in the console's log; the page text and the console's own line."""
    args = ["view", "--robot", robot, "--tracker", tracker, "--controller", f"model:{work / 'model'}", "--trajectory", str(work / "on.csv"),
            "--port", "0", "--duration", str(int(timeout) + 60)]
    with _served(args, work / "view.json", log=True) as (proc, info, _):
        log = _browser.Log(proc)
        driver = _browser.chromium(1280, 900)
        try:
            driver.get(info["url"])
            _browser.until("said the viewer holds control", lambda: "You hold control" in _browser.page_text(driver), timeout)
            button = _browser.until("showed Follow", lambda: driver.find_elements("xpath", "//button[normalize-space(.)='Follow']"),
                                    timeout)
            button[0].click()
            line = log.wait_for("follow done:", timeout)
            _browser.until("showed the follow done", lambda: "follow done" in _browser.page_text(driver), timeout)
            driver.save_screenshot(str(work / "console.png"))
            text = _browser.page_text(driver)
        finally:
            driver.quit()
    return {"log": line, "page": text}


def _replay(work: Path, timeout: float) -> dict:
    """``view --replay run --calibration cal.json`` in headless Chromium: the page's text."""
    args = ["view", "--replay", str(work / "run"), "--calibration", str(work / "cal.json"), "--port", "0",
            "--duration", str(int(timeout) + 60)]
    with _served(args, work / "replay.json") as (_, info, _):
        driver = _browser.chromium(1280, 900)
        try:
            driver.get(info["url"])
            text = _browser.until("showed the run", lambda: "follow run" in _browser.page_text(driver)
                                  and _browser.page_text(driver), timeout)
            # The scene draws after the text: wait (bounded) until the robot shows.
            deadline, pixels = time.monotonic() + timeout, 0
            while time.monotonic() < deadline:
                png = driver.get_screenshot_as_png()
                pixels = _backbone_pixels(png)
                if pixels > 500:
                    break
                time.sleep(0.2)
            (work / "replay.png").write_bytes(png)
        finally:
            driver.quit()
    return {"page": text, "info": info, "backbone_pixels": pixels}


def _backbone_pixels(png: bytes) -> int:
    """Pixels of the backbone's colour (tendonlab.view.scene.BACKBONE_COLOUR) left of the panel."""
    import io

    import numpy as np
    from PIL import Image

    from tendonlab.view.scene import BACKBONE_COLOUR

    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    scene = image[:, : int(image.shape[1] * 0.6)]
    return int((np.abs(scene - np.asarray(BACKBONE_COLOUR)).max(axis=2) < 45).sum())


def run_session(work: Path, transport: str = "line", *, browser: bool = True, seed: int = 1,
                reproduce_steps: tuple[str, ...] = ("workspace_compare",), timeout: float = 180.0) -> dict:
    """The lab session in the folder ``work`` over ``transport`` (``"line"`` or ``"modbus"``):
    a dict of each step's wall time (``seconds``), the follow summary, the console's and the
    replay's page text (None with ``browser=False``) and the collected rows."""
    work.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    serve = ["bench", "serve", *TRANSPORTS[transport], "--port", "0", "--natnet-port", "0", "--speed", "instant",
             "--seed", str(seed)]
    with _served(serve, work / "bench.json") as (_, bench, times["bench serve"]):
        robot, tracker = f"bench:{bench['url']}", bench["natnet"]
        collected, times["collect --step 1"] = _tendonlab(
            ["collect", "--robot", robot, "--tracker", tracker, "--out", "lab.parquet", "--step", "1", "--no-progress", "--json"], work)
        _, times["calibrate"] = _tendonlab(["calibrate", "--data", "lab.parquet", "--out", "cal.json"], work)
        _, times["train supervised"] = _tendonlab(
            ["train", "supervised", "--data", "lab.parquet", "--out", "model", "--preset", "fast", "--no-progress"], work)
        _, times["trajectory circle"] = _tendonlab(
            ["trajectory", "circle", "--data", "lab.parquet", "--out", "on.csv", "--points", "20", "--on-surface"], work)
        followed, times["follow --feedback 3"] = _tendonlab(
            ["follow", "--controller", "model:model", "--robot", robot, "--tracker", tracker, "--trajectory", "on.csv",
             "--feedback", "3", "--out", "run", "--no-progress", "--json"], work)
        console = None
        if browser:
            started = time.perf_counter()
            console = _console_follow(work, robot, tracker, timeout)
            times["view --robot bench (Follow in Chromium)"] = time.perf_counter() - started
    replay = None
    if browser:
        started = time.perf_counter()
        replay = _replay(work, timeout)
        times["view --replay run"] = time.perf_counter() - started
    _, times["reproduce --data"] = _tendonlab(
        ["reproduce", "--data", "lab.parquet", "--quick", "--only", *reproduce_steps, "--out", "report", "--no-progress"], work)
    return {"seconds": times, "collected": collected, "follow": followed, "console": console, "replay": replay}


def _machine() -> str:
    try:
        return _browser.machine()
    except Exception:  # noqa: BLE001 - the page still gets the platform
        return platform.platform()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--transport", choices=["line", "modbus", "both"], default="both")
    parser.add_argument("--work", type=Path, default=None, help="session folder (default: a new temporary one)")
    parser.add_argument("--out", type=Path, default=None, help="results page to write the table into (between its markers)")
    parser.add_argument("--no-browser", action="store_true", help="skip the console and replay steps (no Chromium)")
    args = parser.parse_args(argv)
    import tempfile

    base = args.work or Path(tempfile.mkdtemp(prefix="lab-session-"))
    transports = ["line", "modbus"] if args.transport == "both" else [args.transport]
    results = {}
    for transport in transports:
        results[transport] = run_session(base / transport, transport, browser=not args.no_browser,
                                         reproduce_steps=("workspace_compare", "sl_following"))
        print(json.dumps({transport: results[transport]["seconds"]}), flush=True)
    steps = list(results[transports[0]]["seconds"])
    load = os.getloadavg()[0]
    lines = [BEGIN, "",
             f"Measured {datetime.date.today()} on {_machine()}, load average {load:.1f} at the end, run alone: "
             f"`python benchmarks/lab_session.py --transport {args.transport}`. Wall time of each command, s "
             "(the bench at `--speed instant`: protocol, tracker and computation, no motor time).", "",
             "| step | " + " | ".join(transports) + " |", "|---|" + "---|" * len(transports)]
    for step in steps:
        lines.append(f"| `{step}` | " + " | ".join(f"{results[t]['seconds'].get(step, float('nan')):.1f}" for t in transports) + " |")
    lines.append("| total | " + " | ".join(f"{sum(results[t]['seconds'].values()):.1f}" for t in transports) + " |")
    for t in transports:
        s = results[t]["follow"]["summary"]
        lines.append("")
        lines.append(f"{t}: collected {results[t]['collected'].get('rows', '?')} rows; follow with feedback: measured error "
                     f"mean {s['measured_error']['mean_mm']:.3f} mm, {s['moves_per_point_mean']:.2f} moves per point.")
    lines += ["", END]
    table = "\n".join(lines)
    print(table)
    if args.out is not None:
        text = args.out.read_text() if args.out.exists() else ""
        if BEGIN in text and END in text:
            text = text.split(BEGIN)[0] + table + text.split(END, 1)[1]
        else:
            text = text.rstrip() + "\n\n## The lab session, end to end\n\n" + table + "\n"
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
