"""``tendonlab twin``: build the data twin of a dataset and report its grid (filled nodes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tendonlab.cli._common import print_json
from tendonlab.data.formats import FORMATS
from tendonlab.data.tables import POINT_COLUMNS, action_columns, write_table
from tendonlab.kinematics.calibrated import load_calibrated_model
from tendonlab.robots.twin import DataTwin


def register(sub) -> None:
    p = sub.add_parser(
        "twin",
        help="build the data twin of a grid dataset and report its grid, filled nodes and equal-pull model",
        description=(
            "Builds the DataTwin that the robot SPEC twin:PATH uses and prints its grid: step, nodes, "
            "measured and filled nodes (grid actions without a row, filled from their neighbours), "
            "and the calibrated model of the equal-pull part. --filled writes the filled actions and "
            "their filled tips to a CSV (d1,d2,d3,x,y,z mm)."
        ),
    )
    p.add_argument("data", metavar="FILE", help="grid dataset (.parquet, .csv, ARM-Lab .csv/.txt)")
    p.add_argument("--format", choices=FORMATS, default=None, help="format of FILE (default: from the file)")
    p.add_argument("--calibration", default=None, metavar="CAL.json", help="equal-pull model (default: calibrate on FILE)")
    p.add_argument("--filled", default=None, metavar="CSV", help="write the filled nodes here (never overwritten)")
    p.add_argument("--list", action="store_true", help="list the filled actions in the JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    model = load_calibrated_model(args.calibration) if args.calibration else None
    twin = DataTwin(args.data, model=model, format=args.format, name=f"twin:{args.data}")
    report = twin.fill_report(list_limit=None if args.list else 0)
    if not args.list:
        report.pop("filled_actions_mm")
    if args.filled:
        path = Path(args.filled)
        filled = twin.grid.filled_nodes
        write_table(path, np.column_stack([filled, twin.forward(filled)]), action_columns(3) + POINT_COLUMNS, overwrite=False)
        report["filled_csv"] = str(path)
    print_json({"robot": twin.name, "rows": len(twin.dataset), "frame": twin.frame, **report, "equal_pull_model": twin.calibration_model.to_dict()})
    return 0
