"""Cosserat rod on the full dataset grid: 30,301 canonical commands (0.1 mm steps) in one call.

    python benchmarks/cosserat_grid.py [--step 0.1] [--threads 1] [--weight 9e-4] [--json]

Solves :func:`tendonlab.kinematics.grid.action_grid` (3 cables, ``--step`` mm, 0..10 mm) with a
rod under self-weight (``--weight`` N/mm, horizontal) and a tip load, as one batched
``CosseratRod.solve`` (closed-form starts, inexact Newton), and reports the wall and CPU time,
the Newton steps and the largest boundary residual. Target: under 60 s on the development machine.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--step", type=float, default=0.1, help="grid step, mm (default 0.1: 30,301 commands)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1; the machine is shared)")
    ap.add_argument("--weight", type=float, default=9e-4, help="self-weight, N/mm (default 9e-4)")
    ap.add_argument("--json", action="store_true", help="print the full result as JSON")
    args = ap.parse_args()

    import torch

    from tendonlab.kinematics.cosserat import CosseratRod, RodSegment
    from tendonlab.kinematics.grid import action_grid

    torch.set_num_threads(args.threads)
    grid = action_grid(3, args.step, 10.0)
    rod = CosseratRod(segments=(RodSegment(weight=args.weight),), gravity=(0.0, -1.0, 0.0), tip_force=(0.0, -0.02, 0.0))
    load = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    sol = rod.solve(grid)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    result = {
        "configs": len(grid),
        "steps_per_segment": rod.steps,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "configs_per_s": round(len(grid) / wall, 1),
        "newton_steps": {int(k): int(v) for k, v in enumerate(np.bincount(sol.iterations)) if v},
        "converged": int(sol.converged.sum()),
        "max_residual": float(np.abs(sol.residual).max()),
        "slack_tendons": int((sol.tension <= 0).sum()),
        "torch_threads": args.threads,
        "loadavg_before": [round(x, 2) for x in load],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{result['configs']} configs in {result['wall_s']} s wall ({result['cpu_s']} s cpu), "
              f"{result['converged']} converged, max residual {result['max_residual']:.1e}, Newton steps {result['newton_steps']}; "
              f"load {result['loadavg_before']} -> {result['loadavg_after']}")


if __name__ == "__main__":
    main()
