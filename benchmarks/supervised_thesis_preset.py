"""The thesis's recipe (Algorithm 5: 3 hidden layers, Adam, MSE, batch 32, no refinement) on the
ARM-Lab data, for a given number of epochs, against the default preset, through the data twin.

    python benchmarks/supervised_thesis_preset.py [--epochs 20] [--data ...]

The thesis trained 2000 epochs; that is about 100x the default ``--epochs 20`` here.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--epochs", type=int, default=20)
    args = ap.parse_args()

    from tendonlab.control.follow import follow
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.data import Dataset
    from tendonlab.robots.twin import DataTwin
    from tendonlab.trajectories import circle_from_data

    load = os.getloadavg()
    data = Dataset.load(args.data)
    train_set, test_set = data.split(0.9, seed=0)
    test = test_set.subset(np.arange(2000))
    twin = DataTwin(data)
    surface = twin.reachable_surface()
    circle = circle_from_data(data)
    out = {"loadavg_before": [round(x, 2) for x in load], "epochs": args.epochs, "train_rows": len(train_set), "models": {}}
    cfg = replace(PRESETS["thesis"], inverse_epochs=args.epochs, forward_epochs=args.epochs)
    for name, config in (("thesis", cfg), ("default", PRESETS["default"])):
        result = train_supervised(train_set, config, validation=test_set)
        m = result.model
        held = np.linalg.norm(twin.forward(m.inverse(test.tips)) - test.tips, axis=1)
        res = follow(SupervisedController(m, max_distance=None), twin, circle, surface=surface).summary()
        res = {**res, **res["measured_error"]}  # the deterministic twin: measured = true
        out["models"][name] = {"train_s": round(result.seconds, 1), "heldout_tip_mean_mm": float(held.mean()),
                               "circle_mean_mm": res["mean_mm"], "circle_max_mm": res["max_mm"], "circle_min_mm": res["min_mm"],
                               "circle_floor_mean_mm": res["floor_mean_mm"]}
        print(f"{name:8s} held-out {held.mean():.3f} mm, thesis circle {res['mean_mm']:.3f} mm (floor {res['floor_mean_mm']:.3f}), "
              f"train {result.seconds:.1f} s", flush=True)
    out["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
