"""A dataset through pandas and into a supervised controller, then predictions for new targets.

A CSV that tendonlab writes reads with a plain `pd.read_csv` (its metadata is in `FILE.meta.json`
beside it); `Dataset.from_pandas` takes a DataFrame back, validated like a file.

    python examples/dataset_pandas_supervised.py --data ../shared/data/armlab/measured.csv
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from tendonlab import ConstantCurvature, Dataset, make_controller
from tendonlab.control.learned.config import PRESETS
from tendonlab.control.learned.training import train_supervised
from tendonlab.kinematics.grid import action_grid


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, help="a measured dataset (default: a simulated grid on the model)")
    parser.add_argument("--out", default="pandas-example", help="folder for the CSV and the model")
    parser.add_argument("--quick", action="store_true", help="a coarse grid and 3,000 rows at most")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    if args.data:
        data = Dataset.load(args.data)
    else:
        actions = action_grid(3, 1.0 if args.quick else 0.5, 10.0)
        tips = ConstantCurvature().forward(actions) + np.random.default_rng(0).normal(0, 0.05, (len(actions), 3))
        data = Dataset(actions, tips, {"frame": "base", "robot": "cc + 0.05 mm noise"})
    data.save(out / "data.csv", overwrite=True)

    df = pd.read_csv(out / "data.csv")                      # plain pandas: d1, d2, d3, x, y, z (mm)
    print(f"read {len(df)} rows with columns {list(df.columns)}")
    df = df[df[["d1", "d2", "d3"]].min(axis=1) == 0]        # keep the canonical commands (one cable at 0)
    if args.quick and len(df) > 3000:
        df = df.sample(3000, random_state=0)
    subset = Dataset.from_pandas(df, {"frame": data.frame})
    train, test = subset.split(0.9, seed=0)
    print(f"training on {len(train)} rows, {len(test)} held out")

    result = train_supervised(train, PRESETS["fast"])
    result.model.save(out / "model.safetensors", overwrite=True)
    controller = make_controller(f"model:{out / 'model.safetensors'}")
    commands = controller.predict(test.tips)                # (N, 3) mm for the held-out measured tips
    gap = np.abs(commands - test.actions).mean()
    print(f"held-out rows: predicted commands differ from the measured ones by {gap:.3f} mm per cable on average")


if __name__ == "__main__":
    main()
