"""A step in the ARM-Lab data: rows collected after one point are offset (an analysis, not a fix).

    python benchmarks/armlab_shift.py [--data ../shared/data/armlab/measured.csv]

The rows were collected in lexicographic order of the action (cable 1 slowest, Algorithm 6), the
order of the file. :func:`tendonlab.data.checks.check_shifts` (also ``tendonlab dataset check``)
finds the step: along the grid lines the tip moves smoothly, and at one row it misses the line
before it and the one after it by opposite offsets, and every row collected from there on is
offset against its neighbours collected before (on the face d2 = 0, the node at d1 = 9.3 mm
against d1 = 9.2 mm: the usual ~0.8 mm of one step up to d3 = 8.3 mm, about 6 mm from d3 =
8.5 mm on). Such a step that appears at one point in *collection order* and persists is an
offset of everything measured afterwards (the robot's base or the tip marker moved), not robot
behaviour. This script reports it, and calibrates with and without the rows collected after it.
Nothing in the data is changed.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from tendonlab.data import read_dataset
from tendonlab.data.checks import check_shifts
from tendonlab.kinematics.calibration import calibrate

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(DEFAULT_DATA))
    args = parser.parse_args()
    ds = read_dataset(args.data)
    report = check_shifts(ds)
    if len(report.shifts) != 1:
        raise SystemExit(f"expected one shift, found {len(report.shifts)}: {report.to_dict()['shifts']}")
    shift = report.shifts[0]
    after = np.arange(len(ds)) >= shift.row
    cal_all = calibrate(ds, holdout=0.1, seed=0).report
    cal_before = calibrate(ds.subset(~after), holdout=0.1, seed=0).report
    keys = ("mean", "median", "max")
    out = {
        "load": os.getloadavg(),
        "rows": len(ds),
        "method": report.method,
        "first_row_after_shift": shift.row,
        "action_of_that_row_mm": shift.action,
        "offset_vector_mm": shift.offset_mm,
        "offset_mm": shift.size_mm,
        "rows_collected_after": shift.rows_after,
        "rows_looking_like_single_outliers": len(report.outliers),
        "calibration_all_rows_held_out": {k: cal_all["after"]["held_out_rows"][k] for k in keys},
        "calibration_rows_before_event_held_out": {k: cal_before["after"]["held_out_rows"][k] for k in keys},
        "parameters_all": {k: cal_all["parameters"][k] for k in ("length_mm", "cable_radius_mm")},
        "parameters_before_event": {k: cal_before["parameters"][k] for k in ("length_mm", "cable_radius_mm")},
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
