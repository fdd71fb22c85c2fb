"""Calibrated Cosserat rod on the ARM-Lab data: held-out error and a residual analysis.

    python benchmarks/cosserat_calibration.py [--data ../shared/data/armlab/measured.csv] [--rows 2000]
        [--evaluations 60] [--pieces 1] [--load CAL.json] [--save CAL.json] [--json]

Calibrates the rod with ``calibrate_cosserat`` (the held-out protocol of the constant-curvature
calibration: 10 % of the rows held out, seed 0; the rod fitted on ``--rows`` of the training
rows) or loads a calibration (``--load``), and reports the per-action error on the held-out rows
beside the calibrated constant-curvature model's. The residual analysis asks what is left: the
error by bending magnitude and by the number of pulled cables, and how much of it a smooth
correction in the bending vector explains (a least-squares polynomial of degree 8 in
``b = sum_i d_i (cos psi_i, sin psi_i)`` fitted on the training rows' residuals, evaluated on the
held-out rows), against the data's own leave-out floor (the data twin, 0.138 mm).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def bend_features(actions: np.ndarray, degree: int = 8) -> np.ndarray:
    """Monomials ``bx^i by^j`` (``i + j <= degree``) of the bending vector of ``(N, 3)`` commands."""
    psi = np.pi / 2 + 2 * np.pi * np.arange(actions.shape[1]) / actions.shape[1]
    b = actions @ np.stack([np.cos(psi), np.sin(psi)], axis=1) / 10.0
    cols = [b[:, 0] ** i * b[:, 1] ** j for i in range(degree + 1) for j in range(degree + 1 - i)]
    return np.stack(cols, axis=1)


def analyse(model, train, test) -> dict:
    """Residual analysis of a calibrated model (see the module docstring)."""
    r_test = np.asarray(model.forward(test.actions)) - test.tips
    e = np.linalg.norm(r_test, axis=1)
    sample = np.random.default_rng(0).permutation(len(train))[:6000]
    sub = train.subset(np.sort(sample))
    r_train = np.asarray(model.forward(sub.actions)) - sub.tips
    F = bend_features(sub.actions)
    coef, *_ = np.linalg.lstsq(F, r_train, rcond=None)
    left = np.linalg.norm(r_test - bend_features(test.actions) @ coef, axis=1)
    pulled = (test.actions > 0).sum(axis=1)
    mag = np.linalg.norm(test.actions, axis=1)
    bins = [0, 3, 6, 9, 12, 15]
    return {
        "held_out_mean_mm": float(e.mean()),
        "held_out_median_mm": float(np.median(e)),
        "held_out_p95_mm": float(np.percentile(e, 95)),
        "held_out_max_mm": float(e.max()),
        "by_pulled_cables": {str(k): float(e[pulled == k].mean()) for k in (1, 2) if (pulled == k).any()},
        "by_pull_magnitude_mm": {f"{lo}-{hi}": float(e[(mag >= lo) & (mag < hi)].mean()) for lo, hi in zip(bins, bins[1:])
                                 if ((mag >= lo) & (mag < hi)).any()},
        "mean_bias_mm": r_test.mean(axis=0).tolist(),
        "after_smooth_correction_mean_mm": float(left.mean()),
        "smooth_correction": "degree-8 polynomial in the bending vector, fitted on 6,000 training rows' residuals",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--rows", type=int, default=2000, help="training rows the rod is fitted on (default 2000)")
    ap.add_argument("--evaluations", type=int, default=60, help="least-squares evaluations (default 60)")
    ap.add_argument("--pieces", type=int, default=1, help="pieces of the stiffness profile (default 1)")
    ap.add_argument("--load", default=None, metavar="CAL.json", help="analyse this calibration instead of fitting one")
    ap.add_argument("--save", default=None, metavar="CAL.json", help="write the calibration here")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import torch

    from tendonlab.data import Dataset
    from tendonlab.kinematics.calibrated import load_calibrated_model
    from tendonlab.kinematics.calibration import calibrate
    from tendonlab.kinematics.cosserat_calibration import calibrate_cosserat

    torch.set_num_threads(args.threads)
    load = os.getloadavg()
    data = Dataset.load(args.data)
    train, test = data.split(0.9, seed=0)
    cc = calibrate(data, holdout=0.1, seed=0)
    t0 = time.perf_counter()
    if args.load:
        model, report = load_calibrated_model(args.load), json.loads(Path(args.load).read_text())["report"]
    else:
        cal = calibrate_cosserat(data, holdout=0.1, seed=0, rows=args.rows, max_evaluations=args.evaluations, pieces=args.pieces)
        model, report = cal.model, cal.report
        if args.save:
            cal.save(args.save, overwrite=True)
    seconds = time.perf_counter() - t0
    result = {
        "cosserat": analyse(model, train, test),
        "constant_curvature": analyse(cc.model, train, test),
        "parameters": report["parameters"],
        "solver": report.get("solver"),
        "rows_fitted": report.get("rows_fitted"),
        "calibration_seconds": None if args.load else round(seconds, 1),
        "loadavg_before": [round(x, 2) for x in load],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name in ("constant_curvature", "cosserat"):
            r = result[name]
            print(f"{name:20s} held-out mean {r['held_out_mean_mm']:.3f} mm (median {r['held_out_median_mm']:.3f}, p95 "
                  f"{r['held_out_p95_mm']:.3f}, max {r['held_out_max_mm']:.3f}); after a smooth correction "
                  f"{r['after_smooth_correction_mean_mm']:.3f} mm; by pulled cables {r['by_pulled_cables']}")
        print(f"load {result['loadavg_before']} -> {result['loadavg_after']}")


if __name__ == "__main__":
    main()
