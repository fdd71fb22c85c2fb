"""Benchmark of the thesis's DQN (Algorithm 4) and Experiment 3 (Algorithm 8, Figs 6.8-6.9).

    python benchmarks/rl_thesis_dqn.py --agent runs/thesis-dqn-full   # evaluate a finished run
    python benchmarks/rl_thesis_dqn.py --out runs/dqn-bench             # train the full preset (long)

The full preset is 1500 episodes of at most 400 steps (<= 600,000 steps, a gradient step every
step); on a 2-core machine that takes long, so train it in the background with
``nohup tendonlab train rl --preset thesis-dqn --out runs/thesis-dqn-full &`` and evaluate the
folder here. Reported: the training's wall time, steps and episodes (from ``agent.json``), the
training episodes' outcome (``episodes.csv``: success rate and final distance of the last 100),
the greedy policy from home on the fixed training target, and Experiment 3: the greedy policy
from home to each of the 100 circle points on the model (400-step budget, stop within 0.5 mm),
mean / max / min error and the number of distinct final positions, next to the thesis's.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

import numpy as np

THESIS = {"mean_mm": 54.58, "max_mm": 88.50, "min_mm": 30.87, "distinct_positions": 6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agent", type=Path, help="a trained thesis-dqn agent folder")
    ap.add_argument("--timesteps", type=int, default=None, help="training steps when training here (default the preset's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="folder for results.json and figures")
    args = ap.parse_args()

    from tendonlab.control.follow import follow, plot_errors, plot_path
    from tendonlab.control.rl.agents import Agent
    from tendonlab.control.rl.controller import AgentController
    from tendonlab.control.rl.env import thesis_target
    from tendonlab.control.rl.training import train_agent
    from tendonlab.experiments.rl import circle_targets, distinct_positions
    from tendonlab.robots import make_robot

    report: dict = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "cpus": os.cpu_count(), "thesis": THESIS}
    if args.agent:
        agent = Agent.load(args.agent)
        report["agent"] = str(args.agent)
        episodes_csv = args.agent / "episodes.csv"
    else:
        before = os.getloadavg()
        agent, episodes = train_agent("thesis-dqn", timesteps=args.timesteps, seed=args.seed, progress=True)
        agent.summary["loadavg_before"], agent.summary["loadavg_after"] = before, os.getloadavg()
        episodes_csv = None
        if args.out:
            agent.save(args.out / "agent")
            episodes_csv = None
        rows = [{"return": e.ret, "final_distance_mm": e.final_mm, "length": e.length} for e in episodes]
    report["training"] = agent.summary
    if episodes_csv is not None and episodes_csv.exists():
        with open(episodes_csv) as f:
            rows = list(csv.DictReader(f))
    if rows:
        last = rows[-100:]
        fin = np.array([float(r["final_distance_mm"]) for r in last])
        report["training_last_100_episodes"] = {
            "success_rate_0.5mm": float(np.mean(fin < 0.5)),
            "final_distance_median_mm": float(np.median(fin)),
            "length_mean": float(np.mean([float(r["length"]) for r in last])),
        }

    ctrl = AgentController(agent)
    robot = make_robot("cc")
    tgt = thesis_target()
    r = ctrl.reach(robot, tgt)
    report["training_target"] = {"target_mm": tgt.tolist(), "final_error_mm": float(np.linalg.norm(r.tip - tgt)), "steps": r.steps}
    res = follow(ctrl, make_robot("cc"), circle_targets(), progress=True)
    s = res.summary(steps=True)
    s = {**s, **s["measured_error"]}  # the thesis's error: measured (on the noise-free cc robot also the true one)
    report["experiment3"] = {
        **{k: s[k] for k in ("mean_mm", "max_mm", "min_mm", "median_mm", "steps_mean", "steps_max")},
        "distinct_positions": distinct_positions(res.tips),
    }
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        plot_path(res, args.out / "fig6_8_dqn_circle.png", title="Thesis DQN on the model circle (Algorithm 8)")
        plot_errors(res, args.out / "fig6_9_dqn_errors.png", title="Thesis DQN: error per circle point")
        (args.out / "results.json").write_text(json.dumps(report, indent=1) + "\n")
    e = report["experiment3"]
    print(f"\n{'':<34} {'tendonlab':>10} {'thesis':>10}")
    for key in ("mean_mm", "max_mm", "min_mm", "distinct_positions"):
        print(f"{'Experiment 3 ' + key:<34} {e[key]:>10.3f} {THESIS[key]:>10}")
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
