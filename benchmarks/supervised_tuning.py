"""Optuna tuning of the supervised models on the ARM-Lab data, two workers sharing one journal.

    python benchmarks/supervised_tuning.py [--trials 4] [--trial-epochs 20] [--data ...]

Starts two ``tendonlab train supervised --tune-only`` worker processes on one journal file
(``--trials`` trials each), then trains the best configuration in this process and compares it
with the default preset on the same 2,000 held-out rows and the circle projected onto the twin.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--trials", type=int, default=4, help="trials per worker (default 4)")
    ap.add_argument("--trial-epochs", type=int, default=20)
    args = ap.parse_args()

    import optuna

    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.control.learned.tuning import best_config, make_storage
    from tendonlab.data import Dataset
    from tendonlab.robots.twin import DataTwin
    from tendonlab.trajectories import circle_from_data, onto_surface

    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        journal = Path(tmp) / "study.journal"
        cmd = [sys.executable, "-m", "tendonlab", "train", "supervised", "--data", args.data, "--out", str(Path(tmp) / "m.safetensors"),
               "--tune", str(args.trials), "--tune-only", "--trial-epochs", str(args.trial_epochs), "--storage", f"journal:{journal}",
               "--study", "bench", "--no-progress"]
        started = time.perf_counter()
        workers = [subprocess.Popen(cmd + ["--seed", str(s)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for s in (0, 1)]
        for w in workers:
            _, err = w.communicate()
            if w.returncode:
                raise SystemExit(err.decode()[-2000:])
        tune_seconds = time.perf_counter() - started
        study = optuna.load_study(study_name="bench", storage=make_storage(f"journal:{journal}"))
        config = best_config(study, PRESETS["default"])
        trials = [t.value for t in study.trials if t.value is not None]
        best_value, best_params = study.best_value, study.best_params

    data = Dataset.load(args.data)
    train_set, test_set = data.split(0.9, seed=0)
    test = test_set.subset(np.arange(2000))
    twin = DataTwin(data)
    on = onto_surface(circle_from_data(data), twin.reachable_surface()).points
    out = {"loadavg_before": [round(x, 2) for x in load], "workers": 2, "trials": len(trials), "tuning_wall_s": round(tune_seconds, 1),
           "best_value_command_error_mm": best_value, "best_params": best_params, "models": {}}
    for name, cfg in (("default", PRESETS["default"]), ("tuned", config)):
        result = train_supervised(train_set, cfg, validation=test_set)
        m = result.model
        held = np.linalg.norm(twin.forward(m.inverse(test.tips)) - test.tips, axis=1)
        circ = np.linalg.norm(twin.forward(m.inverse(on)) - on, axis=1)
        out["models"][name] = {"train_s": round(result.seconds, 1), "heldout_tip_mean_mm": float(held.mean()), "surface_circle_open_loop_mm": float(circ.mean())}
        print(f"{name:8s} held-out {held.mean():.4f} mm, surface circle {circ.mean():.4f} mm, train {result.seconds:.1f} s", flush=True)
    out["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
