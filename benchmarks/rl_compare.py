"""Compare RL presets on the model: how the improved agent was chosen.

    python benchmarks/rl_compare.py goal-sac goal-sac-3d goal-td3 [--timesteps N] [--seed S]

Each preset is trained (its own step count unless ``--timesteps``) on the constant-curvature
model and rolled out greedily from home (budget 200 steps, stop within 0.02 mm; batched on the
model, equal to ``AgentController.reach`` on ``cc``) to: 200 random reachable (canonical) targets,
the model circle (Algorithm 7), the circle moved onto the reachable surface, and 200 tips of
random commands in the whole rail cube (a compressed backbone: below the canonical surface).
Prints one line per preset and target set, and the JSON. The machine's load is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from tendonlab.control.follow import follow
from tendonlab.metrics import error_stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("presets", nargs="+")
    ap.add_argument("--timesteps", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from tendonlab.control.rl.controller import AgentController
    from tendonlab.control.rl.targets import ReachableTargets
    from tendonlab.control.rl.training import train_agent
    from tendonlab.experiments.rl import circle_targets, reachable_circle
    from tendonlab.kinematics import ConstantCurvature

    model = ConstantCurvature()
    sets = {
        "random reachable (200)": ReachableTargets(model).sample(np.random.default_rng(12345), 200),
        "model circle (100)": circle_targets().points,
        "circle on the surface (100)": reachable_circle().points,
        "rail cube, compressed (200)": model.forward(np.random.default_rng(5).uniform(0, 10, (200, 3))),
    }
    report = []
    for name in args.presets:
        before = os.getloadavg()
        started = time.perf_counter()
        agent, _ = train_agent(name, timesteps=args.timesteps, seed=args.seed, progress=True)
        seconds = time.perf_counter() - started
        entry = {"preset": name, "timesteps": agent.summary["timesteps"], "train_wall_s": round(seconds, 1), "loadavg_before": before, "loadavg_after": os.getloadavg(), "results": {}}
        for label, targets in sets.items():
            r = follow(AgentController(agent, budget=200, stop_mm=0.02), model, targets)  # batched on the model
            s = error_stats(r.measured_errors, quantiles=(0.99,), within=(0.5,))
            entry["results"][label] = {
                "mean_mm": round(s["mean_mm"], 4),
                "p99_mm": round(s["p99_mm"], 4),
                "within_0.5mm": round(s["within_0.5mm"], 3),
                "steps_mean": round(float(r.steps.mean()), 1),
            }
            print(f"{name:<12} {seconds:6.0f} s  {label:<30} mean {s['mean_mm']:.4f}  p99 {s['p99_mm']:.4f}  <0.5 {s['within_0.5mm']:.3f}  steps {r.steps.mean():.1f}", flush=True)
        report.append(entry)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
