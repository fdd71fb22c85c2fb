"""Feedback under tracker noise on the ARM-Lab data twin: true error, open loop against --feedback 3.

    python benchmarks/feedback_noise.py [--data ../shared/data/armlab/measured.csv] [--frames 16]
        [--heldout 1000] [--seeds 3] [--model MODEL.safetensors] [--json]

The controller is the learned one of ``docs/results-supervised.md`` (``benchmarks/supervised_targets.py``):
the default supervised preset trained on 90 % of the measured rows (seed 0), or ``--model`` for a
checkpoint. The robot is ``twin:DATA?noise=SIGMA`` (independent noise per frame, SIGMA mm per
axis) for SIGMA in 0.1 and 0.3 mm. Targets: the on-surface circle (what ``tendonlab trajectory
circle --data DATA --on-surface`` writes) and the held-back rows' measured tips. For each,
``follow`` open loop and with ``--feedback 3`` (the noise-aware correction) with ``--frames N``
frames averaged per measurement; the true error is the twin's noise-free tip of the final command.
Also measured, for comparison: feedback without averaging, feedback that ignores the noise
(``noise=0``: no band, full steps), and other frame counts. Checks the targets:

* noise 0.1: true mean error with feedback <= 0.6 x open loop, on both target sets;
* noise 0.3: true mean and 95th percentile with feedback <= open loop, on both target sets;

for every noise seed. Prints a table and, with ``--json``, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def _stats(errors: np.ndarray) -> dict:
    return {"mean_mm": round(float(errors.mean()), 4), "p95_mm": round(float(np.percentile(errors, 95)), 4),
            "max_mm": round(float(errors.max()), 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="the ARM-Lab grid dataset")
    ap.add_argument("--model", default=None, help="a trained checkpoint (default: train the default preset here, seed 0)")
    ap.add_argument("--frames", type=int, default=16, help="frames averaged per measurement with feedback (default 16)")
    ap.add_argument("--heldout", type=int, default=1000, help="held-back rows used as targets (default 1000)")
    ap.add_argument("--seeds", type=int, default=3, help="noise seeds of the twin (default 3)")
    ap.add_argument("--json", action="store_true", help="print the full result as JSON")
    args = ap.parse_args()

    from tendonlab.control.feedback import FeedbackController
    from tendonlab.control.follow import follow
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.learned.model import load_model
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.data import Dataset
    from tendonlab.experiments.circles import circle_from_data_with_floor
    from tendonlab.robots.twin import DataTwin

    load_before = os.getloadavg()
    started = time.perf_counter()
    data = Dataset.load(args.data)
    train_set, test_set = data.split(0.9, seed=0)
    if args.model:
        model, controller_note = load_model(args.model), f"checkpoint {args.model}"
    else:
        t0 = time.perf_counter()
        model = train_supervised(train_set, replace(PRESETS["default"], seed=0), progress=False).model
        controller_note = f"default preset trained here on {len(train_set)} rows (90 %, seed 0) in {time.perf_counter() - t0:.1f} s"
    ctrl = SupervisedController(model, name="model", max_distance=None)
    deterministic = DataTwin(data)
    targets = {
        "on-surface circle": circle_from_data_with_floor(data, on_surface=True).points,
        f"{args.heldout} held-back rows": test_set.tips[: args.heldout],
    }

    def twin(noise: float, seed: int) -> DataTwin:
        return DataTwin(data, model=deterministic.calibration_model, noise_std=noise, seed=seed)

    def true_errors(controller, noise, seed, points, frames=None):
        res = follow(controller, twin(noise, seed), points, frames=frames)
        return res.true_errors, float(np.mean([len(c) for c in res.commands]))

    fb = FeedbackController(ctrl, model.jacobian, 3)
    unaware = FeedbackController(ctrl, model.jacobian, 3, noise=0.0)
    band2 = FeedbackController(ctrl, model.jacobian, 3, band=2.0)
    rows, checks = [], []
    for noise in (0.1, 0.3):
        for label, points in targets.items():
            entry = {"noise_mm": noise, "targets": label, "points": int(len(points)), "seeds": []}
            for seed in range(args.seeds):
                open_true, _ = true_errors(ctrl, noise, seed, points)
                fb_true, moves = true_errors(fb, noise, seed, points, frames=args.frames)
                o, f = _stats(open_true), _stats(fb_true)
                run = {"seed": seed, "open_loop_true": o, f"feedback3_{args.frames}frames_true": f, "feedback3_moves_per_point": round(moves, 2),
                       "mean_ratio": round(f["mean_mm"] / o["mean_mm"], 3), "p95_ratio": round(f["p95_mm"] / o["p95_mm"], 3)}
                if noise == 0.1:
                    ok = f["mean_mm"] <= 0.6 * o["mean_mm"]
                    target = "true mean <= 0.6 x open loop"
                else:
                    ok = f["mean_mm"] <= o["mean_mm"] and f["p95_mm"] <= o["p95_mm"]
                    target = "true mean and p95 <= open loop"
                run["met"] = bool(ok)
                checks.append((noise, label, seed, target, ok))
                if seed == 0:  # the comparisons, on the first seed
                    for name, controller, frames in (("feedback3_1frame", fb, 1), ("feedback3_4frames", fb, 4), ("feedback3_64frames", fb, 64),
                                                     ("feedback3_1frame_noise_ignored", unaware, 1),
                                                     (f"feedback3_{args.frames}frames_noise_ignored", unaware, args.frames),
                                                     (f"feedback3_{args.frames}frames_band2", band2, args.frames)):
                        e, m = true_errors(controller, noise, seed, points, frames=frames)
                        run[name + "_true"] = {**_stats(e), "moves_per_point": round(m, 2)}
                entry["seeds"].append(run)
                print(f"noise {noise} {label:24s} seed {seed}: open loop true mean {o['mean_mm']:.4f} p95 {o['p95_mm']:.4f} | "
                      f"--feedback 3, {args.frames} frames: mean {f['mean_mm']:.4f} ({run['mean_ratio']:.2f}x) "
                      f"p95 {f['p95_mm']:.4f} ({run['p95_ratio']:.2f}x), {moves:.2f} moves/pt | {'met' if ok else 'NOT met'}", flush=True)
            rows.append(entry)
    out = {
        "machine": {"cpus": os.cpu_count(), "loadavg_before": [round(x, 2) for x in load_before],
                    "loadavg_after": [round(x, 2) for x in os.getloadavg()]},
        "controller": controller_note,
        "frames_per_measurement": args.frames,
        "seconds": round(time.perf_counter() - started, 1),
        "results": rows,
        "all_met": all(c[-1] for c in checks),
    }
    print(f"\nframes per measurement with feedback: {args.frames}; controller: {controller_note}")
    r0 = [e["seeds"][0] for e in rows]
    columns = (("open", "open_loop_true"), ("fb 1fr", "feedback3_1frame_true"), ("fb 4fr", "feedback3_4frames_true"),
               (f"fb {args.frames}fr", f"feedback3_{args.frames}frames_true"), ("fb 64fr", "feedback3_64frames_true"),
               ("ign 1fr", "feedback3_1frame_noise_ignored_true"), (f"ign {args.frames}fr", f"feedback3_{args.frames}frames_noise_ignored_true"),
               (f"b2 {args.frames}fr", f"feedback3_{args.frames}frames_band2_true"))
    print("true mean error, mm, seed 0 (fb: --feedback 3 with N frames; ign: the same ignoring the noise; b2: band 2)")
    print(f"{'noise':>5} {'targets':24s} " + " ".join(f"{name:>8}" for name, _ in columns))
    for e, r in zip(rows, r0):
        print(f"{e['noise_mm']:>5} {e['targets']:24s} " + " ".join(f"{r[key]['mean_mm']:8.4f}" for _, key in columns))
    print(f"all targets met on every seed: {out['all_met']} ({sum(c[-1] for c in checks)} of {len(checks)} checks); {out['seconds']} s; "
          f"load {out['machine']['loadavg_before']} -> {out['machine']['loadavg_after']}")
    if args.json:
        print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
