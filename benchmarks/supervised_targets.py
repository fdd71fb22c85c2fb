"""The supervised targets on the ARM-Lab data, through the data twin (rows and circles not trained on).

    python benchmarks/supervised_targets.py [--data ../shared/data/armlab/measured.csv] [--seed 0]

Trains the default supervised model on 90 % of the measured rows (seeded split), then measures:
held-out measured targets (tip error through the twin), the thesis-style data circle (error and
its reachability floor), the same circle moved onto the twin's reachable surface (open loop and
--feedback 3), the latency of one prediction, and the calibrated constant-curvature baseline.
Prints a table and one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def _flat(result) -> dict:
    """A follow result's summary with its measured error statistics at the top (the twin here is
    deterministic: measured = true)."""
    s = result.summary()
    return {**s, **s["measured_error"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--heldout", type=int, default=2000, help="held-out rows evaluated (default 2000)")
    args = ap.parse_args()

    from dataclasses import replace

    from tendonlab.control.analytic import AnalyticController
    from tendonlab.control.feedback import FeedbackController
    from tendonlab.control.follow import follow
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.data import Dataset
    from tendonlab.kinematics.calibration import calibrate
    from tendonlab.robots.twin import DataTwin
    from tendonlab.trajectories import circle_from_data, onto_surface

    load = os.getloadavg()
    data = Dataset.load(args.data)
    train_set, test_set = data.split(0.9, seed=args.seed)
    result = train_supervised(train_set, replace(PRESETS["default"], seed=args.seed), progress=True, validation=test_set)
    model = result.model
    twin = DataTwin(data)
    test = test_set.subset(np.arange(min(args.heldout, len(test_set))))
    held = np.linalg.norm(twin.forward(model.inverse(test.tips)) - test.tips, axis=1)
    held_raw = np.linalg.norm(twin.forward(model.inverse_raw(test.tips)) - test.tips, axis=1)

    ctrl = SupervisedController(model, name="model", max_distance=None)
    surface = twin.reachable_surface()
    circle = circle_from_data(data)
    on = onto_surface(circle, surface)
    thesis = follow(ctrl, twin, circle, surface=surface)
    open_loop = follow(ctrl, twin, on, surface=surface)
    fb3 = follow(FeedbackController(ctrl, model.jacobian, 3), twin, on, surface=surface)
    # The same circle at 80 % of the radius, projected: on the measured surface away from its rim
    # (the full-radius projection lands partly on the twin's interpolation across the steps the
    # data has where the collection drifted, e.g. between d1 = 9.2 and 9.3 mm).
    inner = onto_surface(circle_from_data(data, radius_scale=0.8), surface)
    inner_open = follow(ctrl, twin, inner, surface=surface)
    inner_fb3 = follow(FeedbackController(ctrl, model.jacobian, 3), twin, inner, surface=surface)

    cal = calibrate(train_set).model
    cc = AnalyticController(cal, name="cc:calibrated", frame="tracker", max_distance=None)
    cc_held = np.linalg.norm(twin.forward(cc.predict(test.tips)) - test.tips, axis=1)
    cc_circle = follow(cc, twin, on, surface=surface)

    # Latency of one target, warm: the median of single calls.
    one = test.tips[:1][0]
    times = []
    for i in range(1000):
        t0 = time.perf_counter()
        ctrl.predict(test.tips[i % len(test)])
        times.append(time.perf_counter() - t0)
    del one
    out = {
        "machine": {"cpus": os.cpu_count(), "loadavg_before": [round(x, 2) for x in load], "loadavg_after": [round(x, 2) for x in os.getloadavg()]},
        "train_rows": len(train_set),
        "train_seconds": round(result.seconds, 2),
        "heldout_rows": len(test),
        "heldout_tip_mean_mm": float(held.mean()),
        "heldout_tip_median_mm": float(np.median(held)),
        "heldout_tip_p95_mm": float(np.percentile(held, 95)),
        "heldout_tip_mean_raw_inverse_mm": float(held_raw.mean()),
        "thesis_circle": {k: _flat(thesis)[k] for k in ("mean_mm", "max_mm", "min_mm", "floor_mean_mm", "mean_above_floor_mm")},
        "surface_circle_open_loop": {k: _flat(open_loop)[k] for k in ("mean_mm", "median_mm", "max_mm", "min_mm")},
        "surface_circle_feedback3": {k: _flat(fb3)[k] for k in ("mean_mm", "median_mm", "max_mm", "min_mm", "moves_per_point_mean")},
        "inner_surface_circle_open_loop": {k: _flat(inner_open)[k] for k in ("mean_mm", "median_mm", "max_mm", "min_mm")},
        "inner_surface_circle_feedback3": {k: _flat(inner_fb3)[k] for k in ("mean_mm", "median_mm", "max_mm", "min_mm", "moves_per_point_mean")},
        "cc_calibrated_heldout_tip_mean_mm": float(cc_held.mean()),
        "cc_calibrated_surface_circle_mean_mm": float(cc_circle.measured_errors.mean()),
        "latency_one_target_ms": {"median": 1e3 * float(np.median(times)), "p95": 1e3 * float(np.percentile(times, 95))},
    }
    rows = [
        ("held-out measured targets, tip error mean (twin)", out["heldout_tip_mean_mm"], "<= 0.25"),
        ("thesis-style circle, mean error", out["thesis_circle"]["mean_mm"], "thesis 5.37"),
        ("thesis-style circle, mean above floor", out["thesis_circle"]["mean_above_floor_mm"], "<= 0.3"),
        ("circle on reachable surface, open loop mean", out["surface_circle_open_loop"]["mean_mm"], "<= 0.20"),
        ("circle on reachable surface, --feedback 3 mean", out["surface_circle_feedback3"]["mean_mm"], "<= 0.10"),
        ("80 %-radius circle on the surface, open loop mean", out["inner_surface_circle_open_loop"]["mean_mm"], "<= 0.20"),
        ("80 %-radius circle on the surface, --feedback 3 mean", out["inner_surface_circle_feedback3"]["mean_mm"], "<= 0.10"),
        ("calibrated cc baseline, held-out mean", out["cc_calibrated_heldout_tip_mean_mm"], ""),
        ("prediction latency, one target (ms, median)", out["latency_one_target_ms"]["median"], "< 1"),
        ("training time (s)", out["train_seconds"], "< 60"),
    ]
    for name, value, target in rows:
        print(f"{name:52s} {value:10.3f}   {target}")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
