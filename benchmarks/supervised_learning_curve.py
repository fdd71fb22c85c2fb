"""Error against the number of real training rows: pure network vs residual model.

    python benchmarks/supervised_learning_curve.py [--data ../shared/data/armlab/measured.csv]

For 100, 300, 1000, 3000 and all training rows (seeded subsets of a 90 % split), trains the pure
network (default preset) and the residual model (calibrated constant curvature + learned
correction) and measures the tip error on held-out measured targets through the data twin.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--heldout", type=int, default=2000)
    ap.add_argument("--models", default="pure,residual", help="which models to train: pure, residual or both (default)")
    args = ap.parse_args()
    models = set(args.models.split(","))

    from dataclasses import replace

    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.residual import train_residual
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.data import Dataset
    from tendonlab.robots.twin import DataTwin

    load = os.getloadavg()
    data = Dataset.load(args.data)
    rest, test = data.split(0.9, seed=args.seed)
    test = test.subset(np.arange(min(args.heldout, len(test))))
    twin = DataTwin(data)
    order = np.random.default_rng(args.seed).permutation(len(rest))
    table = []
    for n in (100, 300, 1000, 3000, len(rest)):
        sub = rest.subset(np.sort(order[:n]))
        row = {"rows": n}
        if "residual" in models:
            t0 = time.perf_counter()
            res = train_residual(sub)
            t_res = time.perf_counter() - t0
            e_res = np.linalg.norm(twin.forward(res.inverse(test.tips)) - test.tips, axis=1)
            row.update(residual_mean_mm=float(e_res.mean()), residual_median_mm=float(np.median(e_res)), residual_train_s=round(t_res, 1),
                       residual_ridge=res.metadata["ridge"], residual_init_scale=res.metadata["init_scale"])
        if "pure" in models:
            t0 = time.perf_counter()
            pure = train_supervised(sub, replace(PRESETS["default"], seed=args.seed, val_fraction=0.0)).model
            t_pure = time.perf_counter() - t0
            e_pure = np.linalg.norm(twin.forward(pure.inverse(test.tips)) - test.tips, axis=1)
            row.update(pure_mean_mm=float(e_pure.mean()), pure_median_mm=float(np.median(e_pure)), pure_train_s=round(t_pure, 1))
        table.append(row)
        print(f"{n:6d} rows: " + ", ".join(f"{k} {v:.3f} mm" for k, v in row.items() if k.endswith("_mean_mm")), flush=True)
    print(json.dumps({"heldout_rows": len(test), "loadavg_before": [round(x, 2) for x in load],
                      "loadavg_after": [round(x, 2) for x in os.getloadavg()], "table": table}, indent=2))


if __name__ == "__main__":
    main()
