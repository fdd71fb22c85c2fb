"""Continuous following against homing before each point, through the virtual bench at the default
motor speed, with ``--feedback 3`` and averaged measurements.

    python benchmarks/continuous_follow.py [--structures structure1,structure2,structure3]
        [--points 100] [--homing-points 100] [--frames 16] [--feedback 3] [--json]

For each simulated structure, one after another:

1. Calibrate: collect a 1 mm grid (331 moves) through a virtual bench with instant motors (PLC on
   TCP, tip over NatNet, tracker frame, as on the real bench), fit the constant-curvature model
   (``tendonlab calibrate``) and use it as the controller (``cc:CALIBRATION.json``) with
   ``--feedback 3`` (the noise-aware correction, the tracker noise given as the structure's).
2. The trajectory: the section-5.5 circle of that grid (100 points), moved onto the calibrated
   model's reachable surface.
3. Follow it through the virtual bench that ``tendonlab bench serve --robot sim:STRUCTURE`` runs
   (same defaults: runners at 5 mm/s, NatNet at 240 frames/s, TCP), in-process so that the true
   (noise-free) tip of every executed command can be read from the virtual PLC's own log:
   continuous (``follow --continuous``) and homing before each point (the first
   ``--homing-points`` points; the wall time of the whole circle is extrapolated from them when
   fewer than all).

Reports wall time (total and per point), measured error (what the tracker saw) and true error,
for both modes, and checks on structure 1: continuous takes >= 5x less wall time than homing, and
its mean error is within 0.05 mm of the homing mode's. The equivalent commands::

    tendonlab bench serve --robot sim:structure1 --port 5020 --natnet-port 1510
    tendonlab follow --controller cc:cal.json --robot bench:socket://127.0.0.1:5020 \\
        --tracker 'natnet:127.0.0.1:1510?noise=0.1' --trajectory on.csv --continuous --feedback 3 --frames 16
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _stats(e: np.ndarray) -> dict:
    return {"mean_mm": round(float(e.mean()), 4), "p95_mm": round(float(np.percentile(e, 95)), 4), "max_mm": round(float(e.max()), 4)}


def _true_tips(log, before: int, result, continuous: bool) -> np.ndarray | None:
    """The true tip after each point's last command, from the PLC's log entries after ``before``:
    per point a HOME (homing mode) and one MOVE per command sent; None if the log does not add up."""
    entries = log[before:]
    tips, k = [], 0
    for commands in result.commands:
        if not continuous:
            if k >= len(entries) or entries[k].verb != "HOME":
                return None
            k += 1
        k += len(commands)
        if k > len(entries) or entries[k - 1].verb != "MOVE":
            return None
        tips.append(entries[k - 1].tip)
    return np.array(tips)


def run_structure(structure: str, args, workdir: Path) -> dict:
    from tendonlab.control import make_controller
    from tendonlab.control.collect import collect
    from tendonlab.control.feedback import FeedbackController, jacobian_of
    from tendonlab.control.follow import follow
    from tendonlab.kinematics.calibration import calibrate
    from tendonlab.kinematics.reachability import ReachableSurface
    from tendonlab.robots import make_robot
    from tendonlab.robots.simulated import STRUCTURES
    from tendonlab.trajectories import circle_from_data, onto_surface
    from tendonlab.virtual.bench import VirtualBench

    noise = STRUCTURES[structure].nonideal.noise_std
    t0 = time.perf_counter()
    with VirtualBench(f"sim:{structure}", seed=args.seed + 1, speed=None, frame_rate=500.0, keep_log=False) as grid_bench:
        with make_robot(f"bench:{grid_bench.url}", tracker=grid_bench.natnet_spec) as robot:
            data = collect(robot, workdir / f"{structure}_grid.csv", step=1.0, progress=False, log=lambda m: None)
    cal_path = calibrate(data).save(workdir / f"{structure}_cal.json")
    calibration_s = time.perf_counter() - t0
    inner = make_controller(f"cc:{cal_path}", nearest=True)
    controller = FeedbackController(inner, jacobian_of(inner), args.feedback)
    circle = circle_from_data(data, points=args.points)
    on = onto_surface(circle, ReachableSurface.from_model(inner.model))
    out = {"structure": structure, "tracker_noise_std_mm": noise, "calibration_rows": len(data),
           "calibration_s": round(calibration_s, 1), "points": args.points}
    # The bench `tendonlab bench serve --robot sim:STRUCTURE` runs: default speed (5 mm/s), 240 frames/s.
    with VirtualBench(f"sim:{structure}", seed=args.seed, keep_log=True) as bench:
        out["speed_mm_s"] = bench.plc.speed
        with make_robot(f"bench:{bench.url}", tracker=f"{bench.natnet_spec}?noise={noise:g}") as robot:
            robot.home()
            for mode, continuous, points in (("continuous", True, on.points), ("homing", False, on.points[: args.homing_points])):
                before = len(bench.plc.log)
                res = follow(controller, robot, points, continuous=continuous, frames=args.frames,
                             progress=f"{structure} {mode}" if args.progress else False)
                true = _true_tips(bench.plc.log, before, res, continuous)
                entry = {
                    "points_followed": int(len(points)),
                    "seconds": round(res.seconds, 2),
                    "seconds_per_point_mean": round(float(res.point_seconds.mean()), 4),
                    "seconds_per_point_max": round(float(res.point_seconds.max()), 4),
                    "seconds_for_all_points": round(float(res.point_seconds.mean()) * args.points, 1),
                    "extrapolated": bool(len(points) < args.points),
                    "moves_per_point_mean": round(float(np.mean([len(c) for c in res.commands])), 2),
                    "measured_error": _stats(res.measured_errors),
                    "true_error": None if true is None else _stats(np.linalg.norm(true - points, axis=1)),
                }
                out[mode] = entry
                print(f"{structure} {mode:10s}: {entry['seconds']:.1f} s for {len(points)} points "
                      f"({entry['seconds_per_point_mean']:.3f} s/pt), measured mean {entry['measured_error']['mean_mm']:.4f} mm, "
                      f"true mean {entry['true_error']['mean_mm'] if true is not None else float('nan'):.4f} mm, "
                      f"{entry['moves_per_point_mean']:.2f} moves/pt", flush=True)
    c, h = out["continuous"], out["homing"]
    c_mean = c["measured_error"]["mean_mm"]
    # Mean errors compared on the same points (the homing run may follow only the first ones).
    out["speedup"] = round(h["seconds_for_all_points"] / c["seconds_for_all_points"], 2)
    out["mean_error_difference_mm"] = round(c_mean - h["measured_error"]["mean_mm"], 4)
    if c["true_error"] is not None and h["true_error"] is not None:
        out["true_mean_error_difference_mm"] = round(c["true_error"]["mean_mm"] - h["true_error"]["mean_mm"], 4)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--structures", default="structure1,structure2,structure3", help="comma-separated (default all three)")
    ap.add_argument("--points", type=int, default=100, help="circle points (default 100)")
    ap.add_argument("--homing-points", type=int, default=None, help="points followed in homing mode (default: all)")
    ap.add_argument("--frames", type=int, default=16, help="frames averaged per measurement (default 16)")
    ap.add_argument("--feedback", type=int, default=3, help="corrective moves per point (default 3)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the served bench (default 0, as bench serve)")
    ap.add_argument("--progress", action="store_true", help="progress bars")
    ap.add_argument("--json", action="store_true", help="print the full result as JSON")
    args = ap.parse_args()
    args.homing_points = args.points if args.homing_points is None else min(args.homing_points, args.points)
    load_before = os.getloadavg()
    started = time.perf_counter()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for structure in args.structures.split(","):
            results.append(run_structure(structure.strip(), args, Path(tmp)))
    out = {"machine": {"cpus": os.cpu_count(), "loadavg_before": [round(x, 2) for x in load_before],
                       "loadavg_after": [round(x, 2) for x in os.getloadavg()]},
           "frames_per_measurement": args.frames, "feedback": args.feedback, "seconds": round(time.perf_counter() - started, 1),
           "results": results}
    print(f"\n{'structure':<11} {'continuous s':>12} {'homing s':>10} {'speed-up':>8} {'meas. mean c/h (mm)':>20} {'true mean c/h (mm)':>19}")
    for r in results:
        c, h = r["continuous"], r["homing"]
        tc = f"{c['true_error']['mean_mm']:.4f}/{h['true_error']['mean_mm']:.4f}" if c["true_error"] and h["true_error"] else "-"
        hs = f"{h['seconds_for_all_points']:.1f}" + ("*" if h["extrapolated"] else "")
        print(f"{r['structure']:<11} {c['seconds_for_all_points']:>12.1f} {hs:>10} {r['speedup']:>7.1f}x "
              f"{c['measured_error']['mean_mm']:.4f}/{h['measured_error']['mean_mm']:.4f}".rjust(20) + f" {tc:>19}")
    first = next((r for r in results if r["structure"] == "structure1"), None)
    if first is not None:
        met = first["speedup"] >= 5 and abs(first["mean_error_difference_mm"]) <= 0.05
        print(f"structure1: >= 5x less wall time and mean error within 0.05 mm of homing: {'met' if met else 'NOT met'}")
        out["structure1_met"] = bool(met)
    print(f"{out['seconds']} s; load {out['machine']['loadavg_before']} -> {out['machine']['loadavg_after']}"
          + ("; * extrapolated from the points followed" if any(r["homing"]["extrapolated"] for r in results) else ""))
    if args.json:
        print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
