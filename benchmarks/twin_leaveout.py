"""Leave-out accuracy of the data twin (target: mean < 0.25 mm on the ARM-Lab data).

    python benchmarks/twin_leaveout.py [--data ../shared/data/armlab/measured.csv] [--seeds 5] [--sim]

For each seed: build a :class:`~tendonlab.robots.twin.DataTwin` without a random 10 % of the
rows (its calibration, too, sees only the rest), predict the tips of the left-out rows and
compare with their measurements. Also times the twin's build and its prediction rate. ``--sim``
runs the same on a 0.1 mm grid collected on sim:structure1 (noise 0.1 mm per axis).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from tendonlab.data import Dataset, read_dataset
from tendonlab.metrics import error_stats
from tendonlab.robots.twin import DataTwin

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def simulated_grid(step: float = 0.1) -> Dataset:
    from tendonlab.control.collect import collect
    from tendonlab.robots import make_robot

    with tempfile.TemporaryDirectory() as tmp, make_robot("sim:structure1", seed=0) as robot:
        return collect(robot, Path(tmp) / "sim.parquet", step=step, progress=False)


def leaveout(dataset: Dataset, seeds: int, fraction: float = 0.1) -> dict:
    runs = []
    for seed in range(seeds):
        held, kept = dataset.split(fraction, seed)
        started = time.perf_counter()
        twin = DataTwin(kept)
        build = time.perf_counter() - started
        started = time.perf_counter()
        pred = twin.forward(held.actions)
        rate = len(held) / (time.perf_counter() - started)
        stats = error_stats(np.linalg.norm(pred - held.tips, axis=1), quantiles=(0.95,))
        runs.append(
            {
                "seed": seed,
                "held_out": len(held),
                "filled_nodes": twin.fill_report(list_limit=0)["filled_nodes"],
                **{k: stats[k] for k in ("mean_mm", "median_mm", "p95_mm", "max_mm")},
                "build_s": round(build, 2),
                "predictions_per_s": round(rate),
            }
        )
    means = np.array([r["mean_mm"] for r in runs])
    return {
        "rows": len(dataset),
        "fraction_left_out": fraction,
        "mean_of_means_mm": float(means.mean()),
        "worst_mean_mm": float(means.max()),
        "target_mean_mm": 0.25,
        "met": bool(means.max() < 0.25),
        "runs": runs,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(DEFAULT_DATA), help="grid dataset (default: the shared ARM-Lab copy)")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--sim", action="store_true", help="also on a simulated sim:structure1 grid")
    args = parser.parse_args()
    out = {"load_before": os.getloadavg()}
    if Path(args.data).exists():
        out["real"] = {"data": args.data, **leaveout(read_dataset(args.data), args.seeds)}
    else:
        out["real"] = f"skipped: {args.data} not found"
    if args.sim:
        out["simulated"] = {"data": "sim:structure1, 0.1 mm grid, seed 0", **leaveout(simulated_grid(), args.seeds)}
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=2))
    for key in ("real", "simulated"):
        if isinstance(out.get(key), dict):
            r = out[key]
            print(f"{key}: leave-out mean over {len(r['runs'])} seeds {r['mean_of_means_mm']:.3f} mm "
                  f"(worst {r['worst_mean_mm']:.3f}); target < 0.25 mm: {'met' if r['met'] else 'MISSED'}")


if __name__ == "__main__":
    main()
