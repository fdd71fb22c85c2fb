"""The live console against the virtual bench over TCP: latency, display rate, CPU, replay opening.

    python benchmarks/console_latency.py [--trials 20] [--idle-s 10] [--rate-s 5] [--json]

Starts ``tendonlab bench serve --speed instant`` (the PLC over TCP, NatNet at ``--frame-rate``
240 Hz), ``tendonlab view --robot bench:socket://... --tracker natnet:...`` on it, and opens the
page in headless Chromium (Debian's chromium and chromium-driver, through Selenium). Measures:

* **latency**: in the page, the time from typing a new value for cable 1 (6 mm apart from the
  last) to the page's tip readout showing the tip moved by more than 1 mm: page -> server ->
  robot.move over TCP (MOVE, ACK, DONE) -> the NatNet stream -> the live view -> page. Median and
  95th percentile of ``--trials`` moves;
* **display rate**: changes of the page's tip readout per second while idle, counted in the page
  (a MutationObserver) over ``--rate-s`` s, next to the updates per second the server sent (its
  status pane);
* **latency without the browser**: the same moves made by ``Console.set_cable`` (what the slider's
  callback calls) in this process, to the console's readout holding the moved tip;
* **CPU**: the ``tendonlab view`` process's CPU time over ``--idle-s`` s while it streams to the
  open page and nothing moves, in % of one core;
* **replay**: ``tendonlab view --replay`` of the ARM-Lab dataset (``--data``): seconds from starting
  the process to serving, to the page showing its first row, and to the page showing the errors.

The numbers depend on the machine's load: the script prints the load average next to them.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _browser import READOUT, SET_NUMBER, chromium, cpu_seconds, machine, stop, tendonlab

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"

LATENCY_JS = READOUT + SET_NUMBER + """
const [label, value, threshold, done] = arguments;
const before = tipOf(readout().textContent);
const t0 = performance.now();
const observer = new MutationObserver(() => {
  const tip = tipOf(readout().textContent);
  if (tip && Math.hypot(tip[0] - before[0], tip[1] - before[1], tip[2] - before[2]) > threshold) {
    observer.disconnect(); clearTimeout(timer); done(performance.now() - t0);
  }
});
const timer = setTimeout(() => { observer.disconnect(); done(-1); }, 5000);
observer.observe(document.body, {subtree: true, childList: true, characterData: true});
setNumber(label, value);
"""

RATE_JS = READOUT + """
const [seconds, done] = arguments;
let changes = 0, last = readout().textContent;
const observer = new MutationObserver(() => {
  const now = readout().textContent;
  if (now !== last) { changes += 1; last = now; }
});
observer.observe(document.body, {subtree: true, childList: true, characterData: true});
setTimeout(() => { observer.disconnect(); done(changes / seconds); }, seconds * 1000);
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=20, help="slider moves timed (default 20)")
    parser.add_argument("--idle-s", type=float, default=10.0, help="seconds of idle streaming for the CPU share (default 10)")
    parser.add_argument("--rate-s", type=float, default=5.0, help="seconds the display rate is counted (default 5)")
    parser.add_argument("--frame-rate", type=float, default=240.0, help="NatNet frames per second of the virtual bench (default 240)")
    parser.add_argument("--live-rate", type=float, default=40.0, help="the console's --rate, page updates per second (default 40)")
    parser.add_argument("--data", default=str(DEFAULT_DATA), help="dataset to time the replay of (default the ARM-Lab file)")
    parser.add_argument("--window", type=int, nargs=2, default=(1000, 700), metavar=("W", "H"),
                        help="browser window size in pixels (default 1000 700; the scene is drawn in software)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()
    import rich  # viser's banner goes to stderr: stdout holds the results

    rich.reconfigure(stderr=True)
    out = {"machine": machine(), "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "load_before": [round(x, 2) for x in os.getloadavg()], "frame_rate_hz": args.frame_rate, "live_rate_hz": args.live_rate,
           "window": list(args.window)}
    tmp = Path(tempfile.mkdtemp(prefix="console-bench-"))
    bench, info, _ = tendonlab(["bench", "serve", "--speed", "instant", "--port", "0", "--natnet-port", "0",
                                "--frame-rate", str(args.frame_rate)], tmp / "bench.json")
    view = driver = None
    try:
        view, vinfo, _ = tendonlab(["view", "--robot", f"bench:{info['url']}", "--tracker", info["natnet"], "--port", "0",
                                    "--rate", str(args.live_rate)], tmp / "view.json")
        driver = chromium(*args.window)
        driver.set_script_timeout(180)
        driver.get(vinfo["url"])
        driver.execute_async_script(WAIT_TEXT_JS, "You hold control")
        driver.execute_async_script(WAIT_TEXT_JS, "tip [mm]:")
        time.sleep(2.0)
        out["display_rate_hz"] = round(driver.execute_async_script(RATE_JS, args.rate_s), 1)
        sent = re.search(r"page updates: (\d+) per s", driver.find_element("tag name", "body").text)
        out["server_update_rate_hz"] = int(sent.group(1)) if sent else None  # what the server sent (status pane)
        began, cpu0 = time.monotonic(), cpu_seconds(view.pid)
        time.sleep(args.idle_s)
        out["idle_cpu_percent_of_one_core"] = round(100 * (cpu_seconds(view.pid) - cpu0) / (time.monotonic() - began), 1)
        latencies = []
        for k in range(args.trials):
            value = "6" if k % 2 == 0 else "0"
            ms = driver.execute_async_script(LATENCY_JS, "cable 1", value, 1.0)
            if ms < 0:
                raise SystemExit(f"trial {k}: the page's tip never moved after cable 1 went to {value} mm")
            latencies.append(ms)
            time.sleep(0.3)
        out["latency_ms"] = {"median": round(statistics.median(latencies), 1),
                             "p95": round(sorted(latencies)[int(0.95 * (len(latencies) - 1))], 1),
                             "min": round(min(latencies), 1), "max": round(max(latencies), 1), "trials": len(latencies)}
        driver.quit()
        driver = None
        stop(view)
        view = None
        out["server_latency_ms"] = server_latency(info, args.trials, args.live_rate)
    finally:
        if driver is not None:
            driver.quit()
        if view is not None:
            stop(view)
        stop(bench)
    if Path(args.data).exists():
        out["replay"] = replay_timing(args.data, tmp)
    out["load_after"] = [round(x, 2) for x in os.getloadavg()]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    lat = out["latency_ms"]
    print(f"machine {out['machine']}; {out['date']}; load {out['load_before']} -> {out['load_after']}")
    print(f"slider -> robot -> measured tip -> page: median {lat['median']} ms, p95 {lat['p95']} ms "
          f"(min {lat['min']}, max {lat['max']}, {lat['trials']} moves)")
    srv = out["server_latency_ms"]
    print(f"the same without the browser (Console.set_cable to the console's readout): median {srv['median']} ms, "
          f"p95 {srv['p95']} ms")
    print(f"displayed tip updates: {out['display_rate_hz']} per s in the page, {out['server_update_rate_hz']} per s sent "
          f"(console --rate {args.live_rate:g}, NatNet {args.frame_rate:g} Hz)")
    print(f"server CPU while idle-streaming: {out['idle_cpu_percent_of_one_core']} % of one core")
    if "replay" in out:
        r = out["replay"]
        print(f"replay of {r['rows']} rows: serving after {r['serving_s']} s, first row in the page after {r['page_s']} s, "
              f"coloured by error after {r['coloured_s']} s")


WAIT_TEXT_JS = """
const [text, done] = arguments;
const seen = () => document.body.innerText.includes(text);
if (seen()) { done(Date.now()); return; }
const observer = new MutationObserver(() => { if (seen()) { observer.disconnect(); done(Date.now()); } });
observer.observe(document.body, {subtree: true, childList: true, characterData: true});
"""


def server_latency(info: dict, trials: int, rate: float) -> dict:
    """The same moves without the browser: ``Console.set_cable`` (what the slider's callback calls)
    on the bench, to the console's readout holding a tip moved by more than 1 mm."""
    from tendonlab.robots import make_robot
    from tendonlab.view import Console

    def readout_tip(console) -> np.ndarray | None:
        m = re.search(r"tip \[mm\]: ([-0-9.]+), ([-0-9.]+), ([-0-9.]+)", console.panel.readout.content)
        return None if m is None else np.array([float(v) for v in m.groups()])

    times = []
    with make_robot(f"bench:{info['url']}", tracker=info["natnet"]) as robot, Console(robot, port=0, rate=rate) as console:
        until_true(lambda: readout_tip(console) is not None)
        for k in range(trials):
            before = readout_tip(console)
            began = time.perf_counter()
            threading.Thread(target=console.set_cable, args=(0, 6.0 if k % 2 == 0 else 0.0)).start()
            until_true(lambda: np.linalg.norm(readout_tip(console) - before) > 1.0)
            times.append(1000 * (time.perf_counter() - began))
            time.sleep(0.3)
    return {"median": round(statistics.median(times), 1), "p95": round(sorted(times)[int(0.95 * (len(times) - 1))], 1),
            "min": round(min(times), 1), "max": round(max(times), 1), "trials": len(times)}


def until_true(condition, timeout: float = 10.0) -> None:
    """Poll ``condition()`` every millisecond until it is true; exit after ``timeout`` s."""
    deadline = time.perf_counter() + timeout
    while not condition():
        if time.perf_counter() > deadline:
            raise SystemExit("the console's readout never showed the move")
        time.sleep(0.001)


def replay_timing(data: str, tmp: Path) -> dict:
    """Seconds from starting ``tendonlab view --replay DATA`` (the browser already open) to
    serving, to the page showing its first row, and to the page showing the errors (the page's
    own clock, read by a MutationObserver)."""
    driver = chromium(1000, 700)
    try:
        driver.set_script_timeout(180)
        driver.get("about:blank")
        started = time.time()
        proc, info, serving = tendonlab(["view", "--replay", data, "--port", "0"], tmp / "replay.json")
        try:
            driver.get(info["url"])
            page = driver.execute_async_script(WAIT_TEXT_JS, f"row 1 of {info['rows']}") / 1000 - started
            coloured = driver.execute_async_script(WAIT_TEXT_JS, "errors to") / 1000 - started
        finally:
            stop(proc)
    finally:
        driver.quit()
    return {"rows": info["rows"], "serving_s": round(serving, 2), "page_s": round(page, 2), "coloured_s": round(coloured, 2)}


if __name__ == "__main__":
    main()
