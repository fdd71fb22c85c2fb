"""Software overhead per move on the virtual bench with instant motors (target: < 2 ms).

    python benchmarks/bench_overhead.py [--moves 2000] [--frame-rate 240]

For each transport (TCP ``socket://`` and a pty), through the real code path (``Robot.move`` ->
rails check -> relative travel -> pyserial -> virtual PLC -> simulated robot -> ACK/DONE ->
position check): the wall time of one ``move()``, of one ``home()`` + ``move()`` pair, of one
``measure()`` from the NatNet stream (bounded below by the frame period: it waits for fresh
frames), and of one collection step (home, move, measure). The virtual PLC runs in this
process (a thread), so its work is included in the time. The motors are instant, so all of it
is software. Prints a table and JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from tendonlab.robots import make_robot
from tendonlab.robots.bench import BenchRobot
from tendonlab.virtual.bench import VirtualBench


def _stats(samples: list[float]) -> dict:
    a = np.asarray(samples) * 1000.0
    return {"mean_ms": round(float(a.mean()), 3), "median_ms": round(float(np.median(a)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3)}


def _commands(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = np.round(rng.uniform(0, 10, (n, 3)), 1)
    d[np.arange(n), np.arange(n) % 3] = 0.0
    return d


def measure_transport(transport: str, moves: int, frame_rate: float) -> dict:
    cmds = _commands(moves)
    with VirtualBench("sim:structure1", speed=None, transport=transport, frame_rate=frame_rate, keep_log=False) as bench:
        with BenchRobot(bench.url, tracker=bench.natnet_spec) as robot:
            for c in cmds[:50]:  # warm up
                robot.move(c)
            move = []
            for c in cmds:
                t = time.perf_counter()
                robot.move(c)
                move.append(time.perf_counter() - t)
            pair = []
            for c in cmds[: moves // 2]:
                t = time.perf_counter()
                robot.home()
                robot.move(c)
                pair.append(time.perf_counter() - t)
            n_measure = max(50, moves // 20)
            meas = []
            for _ in range(n_measure):
                t = time.perf_counter()
                robot.measure()
                meas.append(time.perf_counter() - t)
            step = []
            for c in cmds[:n_measure]:
                t = time.perf_counter()
                robot.home()
                robot.move(c)
                robot.measure()
                step.append(time.perf_counter() - t)
            resends = robot.link.stats.resends
    return {
        "transport": transport,
        "move": _stats(move),
        "home_plus_move": _stats(pair),
        "measure_natnet": _stats(meas),
        "collect_step": _stats(step),
        "resends": resends,
        "frame_rate_hz": frame_rate,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--moves", type=int, default=2000)
    parser.add_argument("--frame-rate", type=float, default=240.0, help="NatNet frame rate of the virtual Motive, Hz")
    args = parser.parse_args()
    load = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    sim = make_robot("sim:structure1", seed=0)
    cmds = _commands(args.moves)
    t = time.perf_counter()
    for c in cmds:
        sim.move(c)
    direct = (time.perf_counter() - t) / args.moves * 1000
    rows = [measure_transport(tr, args.moves, args.frame_rate) for tr in ("tcp", "pty")]
    print(f"{'transport':9} {'move mean/median/p99 ms':>26} {'home+move mean ms':>18} {'measure mean ms':>16} {'collect step mean ms':>21}")
    for r in rows:
        m = r["move"]
        print(
            f"{r['transport']:9} {m['mean_ms']:>8.3f} / {m['median_ms']:.3f} / {m['p99_ms']:.3f} "
            f"{r['home_plus_move']['mean_ms']:>18.3f} {r['measure_natnet']['mean_ms']:>16.3f} {r['collect_step']['mean_ms']:>21.3f}"
        )
    print(f"(SimulatedRobot.move alone, no bench: {direct:.4f} ms; load average before: {load})")
    print(json.dumps({"results": rows, "sim_move_direct_ms": round(direct, 4), "loadavg_before": load,
                      "loadavg_after": " ".join(Path("/proc/loadavg").read_text().split()[:3]),
                      "python": platform.python_version(), "moves": args.moves}, indent=2))


if __name__ == "__main__":
    main()
