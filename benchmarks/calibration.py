"""Calibration of the constant-curvature model: residuals before/after, held-out rows, fit time.

    python benchmarks/calibration.py [--data ../shared/data/armlab/measured.csv] [--sim]

Fits on 90 % of the rows (seed 0) and reports the per-action error on the other 10 %, before
(nominal model, rigid registration only) and after calibration, with the default fit and with
per-cable slack added; ``--sim`` adds a 0.1 mm grid of
sim:structure2 (cable radius 8 mm in the simulation) to show the fit recovering a known gain.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from tendonlab.data import read_dataset
from tendonlab.kinematics.calibration import calibrate

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def run(dataset, fit=("length", "cable_radius")) -> dict:
    started = time.perf_counter()
    cal = calibrate(dataset, holdout=0.1, seed=0, fit=fit)
    seconds = time.perf_counter() - started
    r = cal.report
    keep = ("n", "mean", "median", "max", "rms", "p95", "per_axis")
    return {
        "rows": r["rows"],
        "fit_s": round(seconds, 2),
        "fit": list(fit),
        "parameters": {k: r["parameters"][k] for k in ("length_mm", "cable_radius_mm", "phi_offset_deg", "cable_order", "slack_mm", "handedness", "straight_tip_in_tracker_mm")},
        "orderings": r["orderings"],
        "before_held_out": {k: r["before"]["held_out_rows"][k] for k in keep},
        "after_held_out": {k: r["after"]["held_out_rows"][k] for k in keep},
        "after_fitted": {k: r["after"]["fitted_rows"][k] for k in keep},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(DEFAULT_DATA))
    parser.add_argument("--sim", action="store_true")
    args = parser.parse_args()
    out = {"load_before": os.getloadavg()}
    if Path(args.data).exists():
        real = read_dataset(args.data)
        out["real"] = {"data": args.data, **run(real)}
        out["real_with_slack"] = {"data": args.data, **run(real, ("length", "cable_radius", "slack"))}
    if args.sim:
        from tendonlab.control.collect import collect
        from tendonlab.robots import make_robot

        with tempfile.TemporaryDirectory() as tmp, make_robot("sim:structure2", seed=0) as robot:
            ds = collect(robot, Path(tmp) / "s2.parquet", step=0.1, progress=False)
        out["simulated_structure2"] = {"data": "sim:structure2, 0.1 mm grid", **run(ds)}
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=2))
    for key in ("real", "real_with_slack", "simulated_structure2"):
        if key in out:
            r = out[key]
            b, a = r["before_held_out"], r["after_held_out"]
            print(f"{key}: held-out mean {b['mean']:.3f} -> {a['mean']:.3f} mm, max {b['max']:.3f} -> {a['max']:.3f} mm; "
                  f"L {r['parameters']['length_mm']:.2f} mm, r {r['parameters']['cable_radius_mm']:.3f} mm; fit {r['fit_s']} s")


if __name__ == "__main__":
    main()
