"""The supervised controller on the simulated two-segment, six-cable robot, with least total pull.

    python benchmarks/two_segment.py [--train-targets 3000] [--grid-step 2.5] [--heldout 200] [--seed 0]

Six cables for a 3-D tip: every target has many commands, and the controller must pick one by a
stated secondary objective, the least total pull (sum of the six displacements). The run:

1. training targets: tips of random commands on the robot's noise-free model (one random cable
   at zero, the others uniform on the rail); their least-pull commands from the analytic
   piecewise constant-curvature inverse (``PiecewiseConstantCurvature.inverse``);
2. collection on ``sim:two-segment`` (tracker noise, backlash): those commands, and a canonical
   grid of ``--grid-step`` mm for the forward network;
3. training: preset ``redundant`` (the inverse network on the least-pull rows, the forward
   network on both);
4. evaluation on held-out reachable targets (another seed) through ``follow`` on a fresh robot:
   measured and noise-free tip errors;
5. the objective: for each command, the least pull that reaches the same noise-free tip
   (``least_pull`` on the model) and 16 other commands that reach it (the solver from random
   starts); the controller's pull above the least, and how often an alternative pulls less.
   The same for the inverse network alone and for the analytic controller.

Prints a table and one JSON object (``--json``: the JSON only).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def reachable_targets(model, rng: np.random.Generator, n: int) -> np.ndarray:
    """Tips ``(n, 3)`` mm of random commands: one random cable at zero, the others uniform."""
    rails = model.rails
    d = rng.uniform(0.0, rails.max_displacement, (n, rails.n_cables))
    d[np.arange(n), rng.integers(0, rails.n_cables, n)] = 0.0
    return model.forward(d)


def objective_check(model, commands: np.ndarray, seed: int, alternatives: int = 16) -> dict:
    """Pull of ``commands`` ``(N, n)`` mm against the least pull and random alternatives that
    reach the same noise-free tips (mm)."""
    from tendonlab.kinematics.redundancy import feasible_alternatives, least_pull, total_pull

    tips = model.forward(commands)
    pull = total_pull(commands)
    best = least_pull(model, tips, on_miss="project")
    gap = pull - total_pull(best.solution)
    alt, ok = feasible_alternatives(model, tips, seed, alternatives)
    alt_pull = np.where(ok, alt.sum(axis=2), np.inf)
    cheaper = ok & (alt_pull < pull[:, None] - 1e-6)
    return {
        "pull_mean_mm": float(pull.mean()),
        "least_pull_mean_mm": float(total_pull(best.solution).mean()),
        "gap_mean_mm": float(gap.mean()),
        "gap_median_mm": float(np.median(gap)),
        "gap_p90_mm": float(np.percentile(gap, 90)),
        "gap_max_mm": float(gap.max()),
        "alternatives_found": int(ok.sum()),
        "alternatives_mean_pull_mm": float(alt_pull[ok].mean()),
        "alternatives_cheaper_fraction": float(cheaper.sum() / max(ok.sum(), 1)),
        "targets_with_a_cheaper_alternative_fraction": float(cheaper.any(axis=1).mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train-targets", type=int, default=3000, help="least-pull rows collected (default 3000)")
    ap.add_argument("--grid-step", type=float, default=2.5, help="canonical grid for the forward network, mm (default 2.5)")
    ap.add_argument("--heldout", type=int, default=200, help="held-out reachable targets (default 200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    args = ap.parse_args()

    from tendonlab.control.analytic import AnalyticController
    from tendonlab.control.collect import collect
    from tendonlab.control.follow import follow
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.kinematics.grid import action_grid
    from tendonlab.metrics import error_stats
    from tendonlab.robots import make_robot

    load = os.getloadavg()
    timings = {}
    robot = make_robot("sim:two-segment", seed=args.seed)
    model = robot.model
    started = time.perf_counter()
    train_targets = reachable_targets(model, np.random.default_rng(1000 + args.seed), args.train_targets)
    least = model.inverse(train_targets, on_miss="project")
    timings["least_pull_labels_s"] = time.perf_counter() - started

    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        rows = collect(robot, Path(tmp) / "least_pull.parquet", actions=least, progress=False)
        grid = collect(robot, Path(tmp) / "grid.parquet", actions=action_grid(6, args.grid_step, 10.0), progress=False)
        timings["collection_s"] = time.perf_counter() - started
    started = time.perf_counter()
    trained = train_supervised(rows, replace(PRESETS["redundant"], seed=args.seed), forward_data=grid)
    timings["training_s"] = time.perf_counter() - started
    net = trained.model

    heldout = reachable_targets(model, np.random.default_rng(2000 + args.seed), args.heldout)
    controller = SupervisedController(net, name="model", max_distance=None)
    started = time.perf_counter()
    result = follow(controller, make_robot("sim:two-segment", seed=args.seed + 1), heldout)
    timings["follow_s"] = time.perf_counter() - started
    commands = np.vstack([c[-1] for c in result.commands])
    raw = net.inverse_raw(heldout)
    analytic = AnalyticController(model, name="pcc", max_distance=None)
    started = time.perf_counter()
    analytic_follow = follow(analytic, make_robot("sim:two-segment", seed=args.seed + 1), heldout)
    timings["analytic_follow_s"] = time.perf_counter() - started
    analytic_commands = np.vstack([c[-1] for c in analytic_follow.commands])
    started = time.perf_counter()
    objective = {
        "controller": objective_check(model, commands, args.seed),
        "inverse_network_alone": objective_check(model, raw, args.seed),
        "analytic_pcc": objective_check(model, analytic_commands, args.seed),
    }
    timings["objective_check_s"] = time.perf_counter() - started

    out = {
        "robot": "sim:two-segment",
        "train_targets": args.train_targets,
        "least_pull_rows": len(rows),
        "grid_rows": len(grid),
        "grid_step_mm": args.grid_step,
        "heldout_targets": args.heldout,
        "seed": args.seed,
        "controller_measured": error_stats(result.measured_errors),
        "controller_noise_free": error_stats(result.true_errors),
        "inverse_network_alone_noise_free": error_stats(np.linalg.norm(model.forward(raw) - heldout, axis=1)),
        "analytic_pcc_measured": error_stats(analytic_follow.measured_errors),
        "analytic_pcc_noise_free": error_stats(analytic_follow.true_errors),
        "objective": objective,
        "validation": trained.metrics,
        "seconds": {k: round(v, 1) for k, v in timings.items()},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_before": [round(v, 2) for v in load],
        "load_after": [round(v, 2) for v in os.getloadavg()],
    }
    if not args.json:
        print(f"{'':32s} {'mean':>8s} {'max':>8s}   (mm, {args.heldout} held-out targets)")
        for key in ("controller_measured", "controller_noise_free", "inverse_network_alone_noise_free",
                    "analytic_pcc_measured", "analytic_pcc_noise_free"):
            print(f"{key:32s} {out[key]['mean_mm']:8.3f} {out[key]['max_mm']:8.3f}")
        print(f"{'total pull':32s} {'mean':>8s} {'gap':>8s} {'gap p90':>8s} {'cheaper alt.':>12s}")
        for key, o in objective.items():
            print(f"{key:32s} {o['pull_mean_mm']:8.2f} {o['gap_mean_mm']:8.3f} {o['gap_p90_mm']:8.3f} "
                  f"{o['alternatives_cheaper_fraction']:12.3%}")
    print(json.dumps(out, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
