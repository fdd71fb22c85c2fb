"""Benchmark of the improved RL agent against its targets: training time, accuracy, transfer.

    python benchmarks/rl_agents.py                      # train goal-sac (full preset), evaluate
    python benchmarks/rl_agents.py --agent runs/goal-sac # evaluate a trained agent folder
    python benchmarks/rl_agents.py --preset goal-td3     # the alternative, for the comparison

Measures, and prints as a table and JSON (``--out DIR`` also saves the JSON and the agent):
* training wall time of the preset, with ``os.getloadavg()`` before and after (the machine may be
  shared: the load says how much);
* on the noise-free constant-curvature model (``cc``), from home, budget 200 steps, through
  ``AgentController.reach`` (every command through ``Robot.move``): the model circle (Algorithm
  7, 100 points) and 200 random reachable targets never used in training: mean / p99 / max final
  error, fraction within 0.5 mm, steps;
* sim-to-real: the same agent (trained on the model only) on the simulated structures 2 and 3
  (their noise, backlash, homing memory, other geometry): the model circle with its
  reachability floor, and 200 random targets from each structure's own reachable set, measured
  and true (noise-free) final errors;
* on the data twin of the ARM-Lab measurements (if found, or ``--data``): built on 90 % of the
  rows, targets = 200 held-out measured tips; the frame and cable labels fitted by 13 probe moves.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from tendonlab.control.follow import follow
from tendonlab.metrics import error_stats

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def _stats(e) -> dict:
    """Mean / median / p99 / max (mm, 5 decimals) and the fractions within 0.5 and 0.1 mm (4 decimals)."""
    s = error_stats(e, quantiles=(0.99,), within=(0.5, 0.1))
    keys = ("mean_mm", "median_mm", "p99_mm", "max_mm", "within_0.5mm", "within_0.1mm")
    return {k: round(s[k], 4 if k.startswith("within") else 5) for k in keys}


def _eval(controller, robot, targets, label: str, *, surface=None) -> dict:
    started = time.perf_counter()
    res = follow(controller, robot, targets, surface=surface, progress=True)
    seconds = time.perf_counter() - started
    out = {"robot": robot.name, "targets": label, "points": len(res.measured_errors), "measured": _stats(res.measured_errors)}
    if res.true_tips is not None:
        out["true"] = _stats(res.true_errors)
    if res.floor is not None:
        out["reachability_floor_mean_mm"] = round(float(res.floor.mean()), 4)
        out["error_to_reachable_mean_mm"] = round(float(res.measured_errors_to_reachable.mean()), 4)
    out["steps_mean"] = round(float(np.mean(res.steps)), 2)
    out["steps_max"] = int(np.max(res.steps))
    out["seconds"] = round(seconds, 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agent", type=Path, help="evaluate this trained agent folder instead of training")
    ap.add_argument("--preset", default="goal-sac", help="preset to train (default goal-sac)")
    ap.add_argument("--timesteps", type=int, default=None, help="training steps (default: the preset's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--targets", type=int, default=200, help="random targets per robot")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="measured dataset for the data twin")
    ap.add_argument("--skip-transfer", action="store_true")
    ap.add_argument("--out", type=Path, help="folder for results.json (and the trained agent)")
    args = ap.parse_args()

    from tendonlab.control.rl.agents import Agent
    from tendonlab.control.rl.controller import AgentController
    from tendonlab.control.rl.targets import ReachableTargets
    from tendonlab.control.rl.training import train_agent
    from tendonlab.experiments.rl import circle_targets, heldout_twin, random_targets, reachable_circle
    from tendonlab.kinematics.reachability import reach_floor
    from tendonlab.robots import STRUCTURES, make_robot

    report: dict = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "cpus": os.cpu_count()}
    if args.agent:
        agent = Agent.load(args.agent)
        report["agent"] = str(args.agent)
        report["training"] = agent.summary
    else:
        load_before = os.getloadavg()
        agent, _ = train_agent(args.preset, timesteps=args.timesteps, seed=args.seed, progress=True)
        load_after = os.getloadavg()
        report["training"] = {**agent.summary, "preset": args.preset, "loadavg_before": load_before, "loadavg_after": load_after}
        if args.out:
            agent.save(args.out / "agent")
    print(json.dumps({"training": report["training"]}, indent=1), flush=True)

    ctrl = AgentController(agent)
    circle = circle_targets()
    results = [
        _eval(ctrl, make_robot("cc"), circle, "model circle (Algorithm 7, 100 points)"),
        _eval(ctrl, make_robot("cc"), random_targets(args.targets), f"{args.targets} random reachable targets"),
    ]
    on_surface = reachable_circle()
    results.append(_eval(ctrl, make_robot("cc"), on_surface, "model circle moved onto the reachable surface"))
    # Part of Algorithm 7's circle lies off the reachable set: no controller beats this floor.
    model = make_robot("cc").model
    floor3 = reach_floor(model, circle.points)
    floor2 = reach_floor(model, circle.points, canonical=True)
    results[0]["floor_any_command_mean_mm"] = round(float(floor3.mean()), 4)
    results[0]["floor_any_command_max_mm"] = round(float(floor3.max()), 4)
    results[0]["floor_canonical_mean_mm"] = round(float(floor2.mean()), 4)
    results[0]["circle_points_reachable_within_0.01mm"] = int(np.sum(floor3 < 0.01))
    results[0]["task_compresses"] = bool(agent.task.compress)
    if not args.skip_transfer:
        for name in ("structure2", "structure3"):
            robot = make_robot(f"sim:{name}", seed=args.seed)
            results.append(_eval(ctrl, robot, circle, "model circle", surface="auto"))
            own = ReachableTargets(STRUCTURES[name].model()).sample(np.random.default_rng(777), args.targets)
            results.append(_eval(ctrl, make_robot(f"sim:{name}", seed=args.seed), own, f"{args.targets} targets from the structure's own reachable set"))
        if args.data and args.data.exists():
            twin, held, floor = heldout_twin(args.data, targets=args.targets)
            tctrl = AgentController(agent)
            r = _eval(tctrl, twin, held.tips, f"{len(held)} held-out measured tips (twin built on 90 % of the rows)")
            r["twin_leave_out_error_mean_mm"] = round(float(floor.mean()), 4)
            r["frame_fit"] = tctrl.frame_for(twin).to_dict()
            results.append(r)
        else:
            print(f"no data twin: {args.data} not found", flush=True)
    report["results"] = results

    print(f"\n{'robot':<28} {'targets':<58} {'mean':>8} {'p99':>8} {'max':>8} {'<0.5':>6} {'steps':>6}")
    for r in results:
        m = r["measured"]
        print(f"{r['robot'][:28]:<28} {r['targets'][:58]:<58} {m['mean_mm']:>8.4f} {m['p99_mm']:>8.4f} {m['max_mm']:>8.3f} {m['within_0.5mm']:>6.3f} {r['steps_mean']:>6.1f}")
        if "true" in r:
            t = r["true"]
            print(f"{'  (true tip)':<28} {'':<58} {t['mean_mm']:>8.4f} {t['p99_mm']:>8.4f} {t['max_mm']:>8.3f} {t['within_0.5mm']:>6.3f}")
    c = results[0]
    print(
        f"model circle floor (nearest reachable point): any command {c['floor_any_command_mean_mm']:.4f} mm mean, "
        f"canonical commands {c['floor_canonical_mean_mm']:.4f} mm mean; {c['circle_points_reachable_within_0.01mm']} of 100 points reachable"
    )
    print(json.dumps(report, indent=1))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results.json").write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
