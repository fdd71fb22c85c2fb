"""How the simulated structure presets compare with the thesis's figures they are tuned to.

    python benchmarks/bench_structures.py [--seeds 5]

For each preset: Experiment 1's homing error (100 random canonical moves from home, each followed
by home; error of each home to the first one: mean/max/min), and the miss of a controller made
for structure 1 (here the exact inverse of structure 1's model, standing in for a controller
learned on structure 1) on a 100-point circle at half bend, home before each point (Algorithm 9).
Averaged over seeds. These are settings, not results: they show the presets are tuned as meant.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from tendonlab.experiments.repeatability import homing_test
from tendonlab.robots import STRUCTURES, make_robot


def homing(spec: str, seed: int, moves: int = 100) -> np.ndarray:
    """Homing errors of seed ``seed``: the run of ``tendonlab repeatability --robot SPEC --seed SEED``
    (robot and moves seeded by ``seed``, as in the report)."""
    return homing_test(make_robot(spec, seed=seed), moves, seed=seed).errors


def circle_miss(spec: str, seed: int) -> float:
    nominal = STRUCTURES["structure1"].model()
    phi = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    pulls = 5.0 * np.cos(nominal.cable_angles[None, :] - phi[:, None])
    targets = nominal.forward(pulls - pulls.min(axis=1, keepdims=True))
    actions = nominal.inverse(targets)
    robot = make_robot(spec, seed=seed)
    errors = []
    for a, p in zip(actions, targets):
        robot.home()
        robot.move(a)
        errors.append(np.linalg.norm(robot.measure() - p))
    return float(np.mean(errors))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    rows = {}
    for name, preset in STRUCTURES.items():
        spec = f"sim:{name}"
        h = np.array([homing(spec, s) for s in range(args.seeds)])
        rows[name] = {
            "homing_mean_mm": round(float(h.mean()), 2),
            "homing_max_mm": round(float(h.max(axis=1).mean()), 2),
            "homing_min_mm": round(float(h.min(axis=1).mean()), 2),
            "structure1_controller_circle_miss_mm": round(float(np.mean([circle_miss(spec, s) for s in range(args.seeds)])), 2),
            "thesis": preset.targets,
        }
    print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
