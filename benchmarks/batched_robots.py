"""Model-based robots run in batches: ``tendonlab forward`` on a Cosserat robot against the batched
API, side by side in one run.

    python benchmarks/batched_robots.py [--rows 3025]

Times (s, wall) of, for the same ``--rows`` random canonical commands:

* ``CosseratRod().forward(actions)`` in this process (the batched API; the rod built fresh), and
  in a new Python process (start-up, the import of torch and reading the CSV included, as for
  the command);
* ``tendonlab forward --robot cosserat --actions A.csv --out P.csv`` (a new process: its start-up
  and import of torch included);
* the same with ``--robot cosserat:CAL.json`` (a Cosserat rod placed in a tracker frame by a
  calibration file; the rod's parameters nominal);
* ``tendonlab forward --robot cc`` for reference.

The goal: the command within 2x the API's time (a new process against a new process). Prints one JSON line per case and a table.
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

ROOT = Path(__file__).resolve().parents[1]


def _cli(args: list[str]) -> float:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "tendonlab", *args], check=True, capture_output=True, env=env)
    return time.perf_counter() - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=3025)
    args = parser.parse_args(argv)
    from tendonlab.data.tables import action_columns, write_table
    from tendonlab.kinematics.calibrated import CalibratedModel
    from tendonlab.kinematics.cosserat import CosseratRod

    work = Path(tempfile.mkdtemp(prefix="batched-"))
    rng = np.random.default_rng(0)
    actions = rng.uniform(0.0, 10.0, (args.rows, 3))
    actions[np.arange(args.rows), rng.integers(0, 3, args.rows)] = 0.0
    write_table(work / "a.csv", actions, action_columns(3))
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    cal = CalibratedModel(CosseratRod(), rotation=rot, translation=np.array([5.0, -3.0, 20.0]), cable_order=(1, 2, 0))
    (work / "cal.json").write_text(json.dumps({"tendonlab_calibration": 1, "model_kind": "cosserat", "calibrated_model": cal.to_dict()}))

    started = time.perf_counter()
    CosseratRod().forward(actions)
    api = time.perf_counter() - started
    rows = {"CosseratRod().forward (API, in process)": api}
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    script = ("import numpy as np; from tendonlab.kinematics.cosserat import CosseratRod; "
              f"a = np.loadtxt({str(work / 'a.csv')!r}, delimiter=',', skiprows=1); CosseratRod().forward(a)")
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", script], check=True, env=env)
    rows["CosseratRod().forward (API, a new Python process)"] = time.perf_counter() - started
    for spec in ("cosserat", f"cosserat:{work / 'cal.json'}", "cc"):
        out = work / f"p-{len(rows)}.csv"
        rows[f"tendonlab forward --robot {spec.split(':')[0]}{':CAL.json' if ':' in spec else ''}"] = _cli(
            ["forward", "--robot", spec, "--actions", str(work / "a.csv"), "--out", str(out), "--no-progress"])
    for name, seconds in rows.items():
        print(json.dumps({"case": name, "rows": args.rows, "seconds": round(seconds, 2), "x_api": round(seconds / api, 2)}))
    print(f"\n| case ({args.rows} rows) | s | x the API |\n|---|---|---|")
    for name, seconds in rows.items():
        print(f"| `{name}` | {seconds:.1f} | {seconds / api:.2f} |")
    print(f"\nload average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
