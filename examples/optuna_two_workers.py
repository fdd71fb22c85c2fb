"""An Optuna study shared by two worker processes, then the best trial trained again.

Each worker is a `tendonlab train supervised --tune-only` process with its own `--worker` number;
both write to one journal file (on several machines: a PostgreSQL URL, see docs/tuning.md).

    python examples/optuna_two_workers.py --out study
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

from tendonlab import ConstantCurvature, Dataset
from tendonlab.control.learned.runs import preset_config, select_rows
from tendonlab.control.learned.tuning import make_storage, replay_trial
from tendonlab.kinematics.grid import action_grid


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="study", help="folder for the dataset and the study journal")
    parser.add_argument("--storage", default=None, help="Optuna storage URL (default: a journal file in --out)")
    parser.add_argument("--trials", type=int, default=3, help="trials per worker (default 3)")
    parser.add_argument("--quick", action="store_true", help="2 trials per worker of 2 epochs")
    args = parser.parse_args(argv)

    import optuna

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    actions = action_grid(3, 1.0, 10.0)                           # 331 commands, mm
    tips = ConstantCurvature().forward(actions) + np.random.default_rng(0).normal(0, 0.05, (len(actions), 3))
    data_path = out / "data.parquet"
    Dataset(actions, tips, {"frame": "base"}).save(data_path, overwrite=True)
    storage = args.storage or f"journal:{out / 'study.journal'}"
    trials, epochs = (2, 2) if args.quick else (args.trials, 5)
    cmd = [sys.executable, "-m", "tendonlab", "train", "supervised", "--data", str(data_path), "--out", str(out / "unused.safetensors"),
           "--preset", "fast", "--tune", str(trials), "--tune-only", "--trial-epochs", str(epochs),
           "--storage", storage, "--study", "example", "--no-progress"]
    workers = [subprocess.Popen(cmd + ["--worker", str(w)], stdout=subprocess.DEVNULL) for w in (1, 2)]
    if any(w.wait() != 0 for w in workers):
        raise SystemExit("a worker failed")

    study = optuna.load_study(study_name="example", storage=make_storage(storage))
    print(f"{len(study.trials)} trials from 2 workers; best {study.best_value:.4f} mm with {study.best_params}")
    rows, _, _ = select_rows(Dataset.load(data_path), preset_config("fast", seed=0))
    print(f"the best trial trained again: {replay_trial(rows, study.best_trial):.4f} mm")


if __name__ == "__main__":
    main()
