"""A step in the ARM-Lab data: rows collected after one point are offset (an analysis, not a fix).

    python benchmarks/armlab_shift.py [--data ../shared/data/armlab/measured.csv]

The rows were collected in lexicographic order of the action (cable 1 slowest, Algorithm 6). On
the face d2 = 0, compare each node at d1 = 9.3 mm with the same node at d1 = 9.2 mm (collected
about 200 rows earlier): up to d3 = 8.3 mm they differ by the usual ~0.8 mm of one step, from
d3 = 8.5 mm on by about 6 mm. The same holds for every later row (d1 = 9.3, d2 > 0 and all of
d1 >= 9.4 against their predecessors collected before the event). Such a step that appears at one
point in *collection order* and persists is an offset of everything measured afterwards (the
robot's base or the tip marker moved), not robot behaviour. This script locates it on the face
d2 = 0 at d1 = 9.3 mm, measures the offset, counts the rows collected after it, and calibrates
with and without those rows. Nothing in the data is changed.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from tendonlab.data import read_dataset
from tendonlab.kinematics.calibration import calibrate

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(DEFAULT_DATA))
    parser.add_argument("--level", type=int, default=93, help="cable-1 level (0.1 mm units) to scan (default 93)")
    args = parser.parse_args()
    ds = read_dataset(args.data)
    steps = np.round(ds.actions * 10).astype(int)
    lut = {tuple(s): i for i, s in enumerate(steps)}
    v = args.level
    scan = []
    for d3 in range(101):
        a, b = lut.get((v, 0, d3)), lut.get((v - 1, 0, d3))
        if a is not None and b is not None:
            scan.append((d3, float(np.linalg.norm(ds.tips[a] - ds.tips[b]))))
    scan = np.array(scan)
    big = scan[:, 1] > 3.0
    first = int(scan[np.argmax(big), 0])  # first d3 (0.1 mm) whose step is large
    last_small = int(scan[~big & (scan[:, 0] < first), 0].max())
    # Everything collected from (v, 0, first) on, in lexicographic (collection) order.
    key = steps[:, 0] * 101 * 101 + steps[:, 1] * 101 + steps[:, 2]
    after = key >= v * 101 * 101 + first
    # Offset: the jump minus the usual one-step move, over the large steps of the scan.
    vec = []
    for d3 in scan[big, 0].astype(int):
        a, b, c = lut.get((v, 0, d3)), lut.get((v - 1, 0, d3)), lut.get((v - 2, 0, d3))
        if None not in (a, b, c):
            vec.append((ds.tips[a] - ds.tips[b]) - (ds.tips[b] - ds.tips[c]))
    shift = np.median(np.array(vec), axis=0)
    cal_all = calibrate(ds, holdout=0.1, seed=0).report
    cal_before = calibrate(ds.subset(~after), holdout=0.1, seed=0).report
    keys = ("mean", "median", "max")
    out = {
        "load": os.getloadavg(),
        "rows": len(ds),
        "scan_level_d1_mm": v / 10,
        "last_usual_step_at_d3_mm": last_small / 10,
        "first_jump_at_d3_mm": first / 10,
        "large_steps_in_scan": int(big.sum()),
        "small_steps_in_scan_after_first_jump": int((~big & (scan[:, 0] > first)).sum()),
        "offset_vector_mm": shift.round(3).tolist(),
        "offset_mm": round(float(np.linalg.norm(shift)), 3),
        "rows_collected_after": int(after.sum()),
        "calibration_all_rows_held_out": {k: cal_all["after"]["held_out_rows"][k] for k in keys},
        "calibration_rows_before_event_held_out": {k: cal_before["after"]["held_out_rows"][k] for k in keys},
        "parameters_all": {k: cal_all["parameters"][k] for k in ("length_mm", "cable_radius_mm")},
        "parameters_before_event": {k: cal_before["parameters"][k] for k in ("length_mm", "cable_radius_mm")},
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
