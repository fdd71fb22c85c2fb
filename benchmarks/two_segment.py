"""The supervised controller on the simulated two-segment, six-cable robot, with least total pull.

    python benchmarks/two_segment.py [--train-targets 3000] [--grid-step 2.5] [--heldout 200] [--seed 0]
                                     [--objective least-taut-pull|least-pull] [--taut-margin 1.0]
                                     [--direction-only] [--tendons-push]

Six cables for a 3-D tip: every target has many commands, and the controller must pick one by a
stated secondary objective: the least total pull (sum of the six displacements) among the
commands that keep every cable taut, each segment compressed by ``--taut-margin`` mm
(``--objective least-taut-pull``, the default: a robot run with its cables under pretension), or among all commands (``--objective least-pull``; half of
those leave a cable slack). "Least pull" below is the chosen objective's. The run:

1. training targets: tips of random commands on the robot's noise-free model (one random cable
   at zero, the others uniform on the rail); their commands of least (taut) pull from the
   analytic piecewise constant-curvature model (``least_taut_pull`` with ``--taut-margin``, or
   ``least_pull``);
2. collection on ``sim:two-segment`` (tracker noise, backlash): those commands, and a canonical
   grid of ``--grid-step`` mm for the forward network;
3. training: preset ``redundant`` with the objective (the inverse network on those rows, the
   forward network on both);
4. evaluation on held-out reachable targets (another seed) through ``follow`` on a fresh robot:
   measured and noise-free tip errors;
5. the objective: for each command, the least pull that reaches the same noise-free tip
   (``least_pull`` on the model) and 16 other commands that reach it (the solver from random
   starts); the controller's pull above the least, and how often an alternative pulls less.
   The same for the inverse network alone and for the analytic controller.
6. the other objective, a tip direction: for each held-out target the tangent at the tip of the
   command it came from (a direction the robot takes there), and that tangent tilted by 0.3 rad
   in a random direction (mostly out of reach); ``least_angle`` on the model: the position error
   and the angle reached, against the angle of the least-pull command (``--direction-only``:
   this step alone, no training).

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


def two_segment_robot(seed: int, tendons_push: bool = False):
    """``sim:two-segment`` with ``seed``; ``tendons_push``: its model's cables push (no slack)."""
    from tendonlab.robots.simulated import PRESETS

    preset = PRESETS["two-segment"]
    if tendons_push:
        preset = replace(preset, model_kwargs={**preset.model_kwargs, "tendons_push": True})
    return preset.robot(seed=seed)


def random_commands(model, rng: np.random.Generator, n: int) -> np.ndarray:
    """Commands ``(n, n_cables)`` mm: one random cable at zero, the others uniform on the rail."""
    rails = model.rails
    d = rng.uniform(0.0, rails.max_displacement, (n, rails.n_cables))
    d[np.arange(n), rng.integers(0, rails.n_cables, n)] = 0.0
    return d


def reachable_targets(model, rng: np.random.Generator, n: int) -> np.ndarray:
    """Tips ``(n, 3)`` mm of :func:`random_commands`."""
    return model.forward(random_commands(model, rng, n))


def _spread(x: np.ndarray) -> dict:
    """Mean, median, 90th percentile and maximum of ``x``."""
    return {"mean": float(x.mean()), "median": float(np.median(x)), "p90": float(np.percentile(x, 90)), "max": float(x.max())}


def direction_check(model, commands: np.ndarray, seed: int, tilt: float = 0.3) -> dict:
    """``least_angle`` at the tips of ``commands`` ``(N, n)`` mm, for their own tip tangents and for
    those tilted by ``tilt`` rad: position error (mm) and angle (rad), against the least pull's angle."""
    from tendonlab.kinematics.redundancy import least_angle, least_pull, tip_angle, tip_tangent
    from tendonlab.metrics import error_stats

    tips, own = model.forward(commands), tip_tangent(model, commands)
    rng = np.random.default_rng(seed)
    axis = np.cross(own, rng.normal(size=own.shape))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    tilted = np.cos(tilt) * own + np.sin(tilt) * np.cross(axis, own)  # own rotated by tilt about axis
    pull = least_pull(model, tips, on_miss="project").solution
    out = {}
    for name, u in (("own_tangent", own), (f"tilted_{tilt:g}_rad", tilted)):
        started = time.perf_counter()
        found = least_angle(model, tips, u, on_miss="project")
        out[name] = {
            "position_error": error_stats(found.error),
            "angle_rad": _spread(found.angle),
            "angle_below_1e-6_rad_fraction": float((found.angle < 1e-6).mean()),
            "least_pull_angle_rad": _spread(tip_angle(model, pull, u)),
            "seconds": round(time.perf_counter() - started, 1),
        }
    return out


def least_of(model, objective: str, tips, **kw):
    """``least_taut_pull`` (``objective == "least-taut-pull"``) or ``least_pull`` of ``tips`` on ``model``."""
    from tendonlab.kinematics.redundancy import least_pull, least_taut_pull

    return (least_taut_pull if objective == "least-taut-pull" else least_pull)(model, tips, **kw)


def objective_check(model, commands: np.ndarray, seed: int, alternatives: int = 16, objective: str = "least-pull",
                    margin: float = 0.0) -> dict:
    """Pull of ``commands`` ``(N, n)`` mm against the least pull (of ``objective``) and random
    alternatives that reach the same noise-free tips (mm; for ``least-taut-pull`` the taut ones),
    and the fraction of commands whose cables are all taut (and keep ``margin`` mm of compression)."""
    from tendonlab.kinematics.redundancy import feasible_alternatives, taut_margins, total_pull

    tips = model.forward(commands)
    pull = total_pull(commands)
    best = least_of(model, objective, tips, on_miss="project", **({"margin": margin} if objective == "least-taut-pull" else {}))
    gap = pull - total_pull(best.solution)
    alt, ok = feasible_alternatives(model, tips, seed, alternatives)
    if objective == "least-taut-pull":
        ok &= (taut_margins(alt.reshape(-1, alt.shape[2]), model.cables_per_segment).min(axis=1) >= margin).reshape(ok.shape)
    alt_pull = np.where(ok, alt.sum(axis=2), np.inf)
    cheaper = ok & (alt_pull < pull[:, None] - 1e-6)
    slack = model.slack(commands).max(axis=1)
    return {
        "objective": objective,
        "taut_fraction": float((slack == 0.0).mean()),
        "slack_max_mm": float(slack.max()),
        "margin_met_fraction": float((taut_margins(commands, model.cables_per_segment).min(axis=1) >= margin - 1e-6).mean()),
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
    ap.add_argument("--tendons-push", action="store_true",
                    help="the robot's model without slack (PiecewiseConstantCurvature(tendons_push=True): cables push)")
    ap.add_argument("--objective", choices=("least-taut-pull", "least-pull"), default="least-taut-pull",
                    help="the secondary objective of the labels and the controller (default least-taut-pull)")
    ap.add_argument("--taut-margin", type=float, default=1.0,
                    help="least-taut-pull: the compression (mm) every segment keeps, a pretension (default 1; 0: just taut)")
    ap.add_argument("--direction-only", action="store_true", help="only step 6, the tip-direction objective (no training)")
    args = ap.parse_args()
    if args.direction_only:
        load = os.getloadavg()
        model = two_segment_robot(args.seed, args.tendons_push).model
        commands = random_commands(model, np.random.default_rng(2000 + args.seed), args.heldout)
        out = {"heldout_targets": args.heldout, "seed": args.seed, "direction": direction_check(model, commands, args.seed),
               "machine": f"{platform.machine()}, {os.cpu_count()} cores", "load_before": [round(v, 2) for v in load],
               "load_after": [round(v, 2) for v in os.getloadavg()]}
        if not args.json:
            _print_direction(out["direction"], args.heldout)
        print(json.dumps(out, indent=None if args.json else 2))
        return

    from tendonlab.control.analytic import AnalyticController
    from tendonlab.control.collect import collect
    from tendonlab.control.follow import follow
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.kinematics.grid import action_grid
    from tendonlab.metrics import error_stats

    load = os.getloadavg()
    timings = {}
    robot = two_segment_robot(args.seed, args.tendons_push)
    model = robot.model
    started = time.perf_counter()
    train_targets = reachable_targets(model, np.random.default_rng(1000 + args.seed), args.train_targets)
    taut = {"margin": args.taut_margin} if args.objective == "least-taut-pull" else {}
    least = least_of(model, args.objective, train_targets, on_miss="project", **taut).solution
    timings["least_pull_labels_s"] = time.perf_counter() - started

    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        rows = collect(robot, Path(tmp) / "least_pull.parquet", actions=least, progress=False)
        grid = collect(robot, Path(tmp) / "grid.parquet", actions=action_grid(6, args.grid_step, 10.0), progress=False)
        timings["collection_s"] = time.perf_counter() - started
    started = time.perf_counter()
    trained = train_supervised(rows, replace(PRESETS["redundant"], seed=args.seed, objective=args.objective,
                                                taut_margin=args.taut_margin), forward_data=grid)
    timings["training_s"] = time.perf_counter() - started
    net = trained.model

    heldout_commands = random_commands(model, np.random.default_rng(2000 + args.seed), args.heldout)
    heldout = model.forward(heldout_commands)
    controller = SupervisedController(net, name="model", max_distance=None)
    started = time.perf_counter()
    result = follow(controller, two_segment_robot(args.seed + 1, args.tendons_push), heldout)
    timings["follow_s"] = time.perf_counter() - started
    commands = np.vstack([c[-1] for c in result.commands])
    # The held-out targets a command of the objective reaches on the model (taut: not every tip of a random command).
    reachable = least_of(model, args.objective, heldout, on_miss="project", **taut).error <= 1e-3
    raw = net.inverse_raw(heldout)
    analytic = AnalyticController(model, name="pcc", max_distance=None,
                                  inverse_options={"taut": args.taut_margin} if args.objective == "least-taut-pull" else None)
    started = time.perf_counter()
    analytic_follow = follow(analytic, two_segment_robot(args.seed + 1, args.tendons_push), heldout)
    timings["analytic_follow_s"] = time.perf_counter() - started
    analytic_commands = np.vstack([c[-1] for c in analytic_follow.commands])
    started = time.perf_counter()
    objective = {
        "controller": objective_check(model, commands, args.seed, objective=args.objective, margin=args.taut_margin),
        "inverse_network_alone": objective_check(model, raw, args.seed, objective=args.objective, margin=args.taut_margin),
        "analytic_pcc": objective_check(model, analytic_commands, args.seed, objective=args.objective, margin=args.taut_margin),
    }
    timings["objective_check_s"] = time.perf_counter() - started
    direction = direction_check(model, heldout_commands, args.seed)

    out = {
        "robot": "sim:two-segment" + (" (tendons_push=True)" if args.tendons_push else ""),
        "secondary_objective": args.objective,
        "taut_margin_mm": args.taut_margin,
        "labels_taut_fraction": float((model.slack(least).max(axis=1) == 0.0).mean()),
        "train_targets": args.train_targets,
        "least_pull_rows": len(rows),
        "grid_rows": len(grid),
        "grid_step_mm": args.grid_step,
        "heldout_targets": args.heldout,
        "seed": args.seed,
        "controller_measured": error_stats(result.measured_errors),
        "controller_noise_free": error_stats(result.true_errors),
        "heldout_reachable_fraction": float(reachable.mean()),
        "controller_measured_on_reachable": error_stats(result.measured_errors[reachable]),
        "controller_noise_free_on_reachable": error_stats(result.true_errors[reachable]),
        "inverse_network_alone_noise_free": error_stats(np.linalg.norm(model.forward(raw) - heldout, axis=1)),
        "analytic_pcc_measured": error_stats(analytic_follow.measured_errors),
        "analytic_pcc_noise_free": error_stats(analytic_follow.true_errors),
        "objective": objective,
        "direction": direction,
        "validation": trained.metrics,
        "seconds": {k: round(v, 1) for k, v in timings.items()},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_before": [round(v, 2) for v in load],
        "load_after": [round(v, 2) for v in os.getloadavg()],
    }
    if not args.json:
        print(f"{'':32s} {'mean':>8s} {'max':>8s}   (mm, {args.heldout} held-out targets)")
        for key in ("controller_measured", "controller_noise_free", "controller_measured_on_reachable",
                    "controller_noise_free_on_reachable", "inverse_network_alone_noise_free",
                    "analytic_pcc_measured", "analytic_pcc_noise_free"):
            print(f"{key:32s} {out[key]['mean_mm']:8.3f} {out[key]['max_mm']:8.3f}")
        print(f"{'total pull (' + args.objective + ')':32s} {'mean':>8s} {'gap':>8s} {'gap p90':>8s} {'cheaper alt.':>12s} "
              f"{'taut':>7s}")
        for key, o in objective.items():
            print(f"{key:32s} {o['pull_mean_mm']:8.2f} {o['gap_mean_mm']:8.3f} {o['gap_p90_mm']:8.3f} "
                  f"{o['alternatives_cheaper_fraction']:12.3%} {o['taut_fraction']:7.1%}")
        _print_direction(direction, args.heldout)
    print(json.dumps(out, indent=None if args.json else 2))


def _print_direction(direction: dict, n: int) -> None:
    print(f"{'tip direction (least angle)':32s} {'pos. mean':>9s} {'pos. max':>9s} {'angle mean':>10s} {'p90':>8s} "
          f"{'max':>8s} {'< 1e-6':>7s} {'least pull':>10s}   (mm, rad; {n} targets)")
    for key, o in direction.items():
        a, lp = o["angle_rad"], o["least_pull_angle_rad"]
        print(f"{key:32s} {o['position_error']['mean_mm']:9.2e} {o['position_error']['max_mm']:9.2e} {a['mean']:10.2e} "
              f"{a['p90']:8.2e} {a['max']:8.2e} {o['angle_below_1e-6_rad_fraction']:7.1%} {lp['mean']:10.3f}")


if __name__ == "__main__":
    main()
