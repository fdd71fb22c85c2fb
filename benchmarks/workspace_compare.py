"""Experiment 2: measured vs model workspace, every method (thesis: 2.93 mm mean, 7.47 mm max).

    python benchmarks/workspace_compare.py [--data ../shared/data/armlab/measured.csv] [--sim]

Runs :func:`tendonlab.experiments.workspace_compare.compare_workspaces` (the same code as
``tendonlab workspace compare``) against the nominal model and prints a table and the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from tendonlab.data import read_dataset
from tendonlab.experiments.workspace_compare import compare_workspaces, table

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def run(dataset) -> dict:
    started = time.perf_counter()
    r = compare_workspaces(dataset)
    seconds = time.perf_counter() - started
    return {"seconds": round(seconds, 2), "methods": r.summary["methods"], "calibration": r.summary["calibration"]["parameters"], "table": table(r.summary)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(DEFAULT_DATA))
    parser.add_argument("--sim", action="store_true", help="also on a 0.1 mm grid of sim:structure1")
    args = parser.parse_args()
    out = {"load_before": os.getloadavg()}
    if Path(args.data).exists():
        out["real"] = {"data": args.data, **run(read_dataset(args.data))}
    if args.sim:
        from tendonlab.control.collect import collect
        from tendonlab.robots import make_robot

        with tempfile.TemporaryDirectory() as tmp, make_robot("sim:structure1", seed=0) as robot:
            ds = collect(robot, Path(tmp) / "s1.parquet", step=0.1, progress=False)
        out["simulated_structure1"] = {"data": "sim:structure1, 0.1 mm grid", **run(ds)}
    out["load_after"] = os.getloadavg()
    tables = {k: v.pop("table") for k, v in out.items() if isinstance(v, dict) and "table" in v}
    print(json.dumps(out, indent=2))
    for key, text in tables.items():
        print(f"\n{key}:\n{text}")


if __name__ == "__main__":
    main()
