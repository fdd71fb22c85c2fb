"""The model benchmark (in the spirit of Rao et al. 2021): accuracy, time, data efficiency, tip load.

    python benchmarks/cosserat_models.py --part accuracy  [--data ../shared/data/armlab/measured.csv] [--cosserat CAL.json]
    python benchmarks/cosserat_models.py --part learning  [--prior cc,cosserat] [--rows 100,300,1000]
    python benchmarks/cosserat_models.py --part tipload

``accuracy``: every model against the held-back rows of the ARM-Lab data (the 10 % that the
calibrations hold out, seed 0): nominal models with a rigid registration fitted on the training
rows, calibrated models as calibrated on the training rows; per-action error (mean, median, p95,
max) and the computation time per configuration, all held-back rows in one call (batched) and one
row alone (single). ``--cosserat`` reuses a calibration file instead of fitting one (``--fit-rows``
of the training rows, default 1000). The piecewise constant-curvature model joins with one
segment (the measured robot has one).

``learning``: the residual model on each prior at 100, 300 and 1,000 training rows, the protocol
of ``benchmarks/supervised_learning_curve.py`` (seeded subsets of the same 90 % split, 2,000
held-out targets, commands from the model's inverse measured through the data twin), for each
``--seeds`` and two ways of choosing the training rows (``--design``): a random subset, or the
rows of a well-spread design (``tendonlab collect --spread N``: farthest-point over the commands).

``tipload``: a Cosserat rod (the nominal one) as the simulated robot with a point load at the tip
(0 to 0.5 N, along base -x), measured on the 1 mm grid; the constant-curvature model and the
Cosserat rod (only its tip load fitted) are calibrated to those measurements (80 %) and judged on
the rest.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def _stats(err) -> dict:
    return {"mean_mm": float(err.mean()), "median_mm": float(np.median(err)), "p95_mm": float(np.percentile(err, 95)),
            "max_mm": float(err.max()), "n": int(len(err))}


def accuracy(args) -> dict:
    from tendonlab.data import Dataset
    from tendonlab.geometry import RigidTransform
    from tendonlab.kinematics import ConstantCurvature
    from tendonlab.kinematics.calibrated import CalibratedModel, load_calibrated_model, model_kind
    from tendonlab.kinematics.calibration import calibrate
    from tendonlab.kinematics.cosserat import CosseratRod
    from tendonlab.kinematics.cosserat_calibration import calibrate_cosserat

    data = Dataset.load(args.data)
    train, test = data.split(0.9, seed=0)
    cc_cal, t_cc = _timed(lambda: calibrate(data, holdout=0.1, seed=0))
    order = list(cc_cal.model.cable_order)
    if args.cosserat:
        cos_model, t_cos = load_calibrated_model(args.cosserat), None
    else:
        cal, t_cos = _timed(lambda: calibrate_cosserat(data, holdout=0.1, seed=0, rows=args.fit_rows))
        cos_model = cal.model
    models = {}
    for name, nominal in (("constant curvature (nominal)", ConstantCurvature()), ("Cosserat rod (nominal)", CosseratRod())):
        rigid = RigidTransform.fit(np.asarray(nominal.forward(train.actions[:, order])), train.tips)
        models[name] = CalibratedModel(nominal, rigid.rotation, rigid.translation, tuple(order))
    from tendonlab.kinematics import PiecewiseConstantCurvature

    pcc = PiecewiseConstantCurvature(lengths=(110.0,))  # one segment: the robot has one
    rigid = RigidTransform.fit(np.asarray(pcc.forward(train.actions[:, order])), train.tips)
    models["PCC, one segment (nominal)"] = CalibratedModel(pcc, rigid.rotation, rigid.translation, tuple(order))
    models["constant curvature (calibrated)"] = cc_cal.model
    models["Cosserat rod (calibrated)"] = cos_model
    rows = []
    for name, model in models.items():
        rod = model_kind(model) == "cosserat"
        fresh = CalibratedModel.from_dict(model.to_dict()) if rod else model  # a rod without remembered solutions
        pred, batch = _timed(fresh.forward, test.actions)
        singles = [_timed((CalibratedModel.from_dict(model.to_dict()) if rod else model).forward, row)[1] for row in test.actions[:5]]
        rows.append({"model": name, **_stats(np.linalg.norm(pred - test.tips, axis=1)),
                     "batched_ms_per_config": 1e3 * batch / len(test), "single_ms": 1e3 * float(np.median(singles))})
    return {"held_back_rows": len(test), "training_rows": len(train), "calibration_seconds": {"cc": t_cc, "cosserat": t_cos},
            "cosserat_file": args.cosserat, "table": rows}


def learning(args) -> dict:
    from tendonlab.control.learned.residual import train_residual
    from tendonlab.data import Dataset
    from tendonlab.kinematics.grid import spread_indices
    from tendonlab.robots.twin import DataTwin

    data = Dataset.load(args.data)
    rest, test = data.split(0.9, seed=0)
    test = test.subset(np.arange(min(2000, len(test))))
    twin = DataTwin(data)
    table = []
    for prior in args.prior.split(","):
        for n in (int(x) for x in args.rows.split(",")):
            for design in args.design.split(","):
                for seed in (int(x) for x in args.seeds.split(",")):
                    # "random": a seeded random subset of the training rows (seed 0 is the subset of
                    # benchmarks/supervised_learning_curve.py); "spread": the training rows a
                    # well-spread design of n commands picks (collect --spread n --seed S).
                    pick = (np.sort(np.random.default_rng(seed).permutation(len(rest))[:n]) if design == "random"
                            else spread_indices(rest.actions, n, seed=seed))
                    sub = rest.subset(pick)
                    res, t_train = _timed(lambda: train_residual(sub, prior=prior))
                    cmds, t_inv = _timed(res.inverse, test.tips)
                    err = np.linalg.norm(twin.forward(cmds) - test.tips, axis=1)
                    row = {"prior": prior, "rows": n, "design": design, "seed": seed, "mean_mm": float(err.mean()),
                           "median_mm": float(np.median(err)), "train_s": round(t_train, 1), "inverse_s": round(t_inv, 1),
                           "ridge": res.metadata["ridge"]}
                    table.append(row)
                    print(f"{prior:9s} {n:5d} rows, {design} seed {seed}: {row['mean_mm']:.3f} mm mean "
                          f"(train {t_train:.0f} s, inverse {t_inv:.0f} s)", flush=True)
    return {"heldout_targets": len(test), "table": table}


def tipload(args) -> dict:
    from dataclasses import replace

    from tendonlab.data import Dataset
    from tendonlab.kinematics.calibration import calibrate
    from tendonlab.kinematics.cosserat import CosseratRod
    from tendonlab.kinematics.cosserat_calibration import calibrate_cosserat
    from tendonlab.kinematics.grid import action_grid

    robot = CosseratRod()
    grid = action_grid(3, 1.0, 10.0)
    rows = []
    for load in (0.0, 0.05, 0.1, 0.2, 0.5):
        loaded = replace(robot, tip_force=(-load, 0.0, 0.0))
        data = Dataset(grid, loaded.forward(grid), {"frame": "tracker", "source": f"Cosserat rod, {load} N at the tip"})
        cc = calibrate(data, holdout=0.2, seed=0)
        cos = calibrate_cosserat(data, fit=("tip_load",), holdout=0.2, seed=0, max_evaluations=20)
        moved = np.linalg.norm(data.tips - robot.forward(grid), axis=1)
        row = {"tip_load_N": load, "tip_moves_mean_mm": float(moved.mean()), "tip_moves_max_mm": float(moved.max()),
               "cc_calibrated_held_out_mean_mm": cc.report["after"]["held_out_rows"]["mean"],
               "cc_calibrated_held_out_max_mm": cc.report["after"]["held_out_rows"]["max"],
               "cosserat_calibrated_held_out_mean_mm": cos.report["after"]["held_out_rows"]["mean"],
               "cosserat_fitted_tip_load_N": cos.report["parameters"]["tip_load_N"]}
        rows.append(row)
        print(f"tip load {load:.2f} N: tip moves {moved.mean():.3f} mm mean ({moved.max():.3f} max); calibrated CC "
              f"{row['cc_calibrated_held_out_mean_mm']:.3f} mm mean ({row['cc_calibrated_held_out_max_mm']:.3f} max) on held-out "
              f"rows; Cosserat with its tip load fitted {row['cosserat_calibrated_held_out_mean_mm']:.4f} mm", flush=True)
    return {"configs": len(grid), "robot": robot.to_dict(), "table": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=["accuracy", "learning", "tipload"], required=True)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--cosserat", default=None, metavar="CAL.json", help="accuracy: a Cosserat calibration to use instead of fitting one")
    ap.add_argument("--fit-rows", type=int, default=1000, help="accuracy: training rows the Cosserat rod is fitted on (default 1000)")
    ap.add_argument("--prior", default="cc,cosserat", help="learning: priors (default cc,cosserat)")
    ap.add_argument("--rows", default="100,300,1000", help="learning: training rows (default 100,300,1000)")
    ap.add_argument("--design", default="random,spread", help="learning: how the training rows are chosen: random, spread "
                                                               "(collect --spread) or both (default)")
    ap.add_argument("--seeds", default="0,1,2,3,4", help="learning: seeds of the subsets (default 0,1,2,3,4)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    load = os.getloadavg()
    result = {"accuracy": accuracy, "learning": learning, "tipload": tipload}[args.part](args)
    result.update(loadavg_before=[round(x, 2) for x in load], loadavg_after=[round(x, 2) for x in os.getloadavg()])
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
