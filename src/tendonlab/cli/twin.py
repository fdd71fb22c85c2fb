"""``tendonlab twin``: build the data twin of a dataset and report its grid (filled nodes)."""

from __future__ import annotations

import numpy as np

from tendonlab.cli._common import add_data_option, add_json_option, add_output_option, command_parser, refuse_existing, report
from tendonlab.data.tables import POINT_COLUMNS, action_columns, write_table
from tendonlab.kinematics.calibrated import load_calibrated_model
from tendonlab.robots.twin import DataTwin


def register(sub) -> None:
    p = command_parser(
        sub, "twin",
        help="build the data twin of a grid dataset and report its grid, filled nodes and equal-pull model",
        description=(
            "Builds the DataTwin that the robot SPEC twin:PATH uses and reports its grid: step, nodes, "
            "measured and filled nodes (grid actions without a row, filled from their neighbours), "
            "and the calibrated model of the equal-pull part. --out writes the filled actions and "
            "their filled tips to a CSV (d1,d2,d3,x,y,z mm)."
        ),
        examples=[
            "tendonlab twin --data measured.csv",
            "tendonlab twin --data measured.csv --out filled.csv --list --json",
        ],
    )
    add_data_option(p, help="grid dataset (.parquet, .csv, ARM-Lab .csv/.txt)")
    p.add_argument("--calibration", default=None, metavar="CAL.json", help="equal-pull model (default: calibrate on --data)")
    add_output_option(p, metavar="CSV", required=False, help="write the filled nodes (d1,d2,d3,x,y,z mm) to this CSV")
    p.add_argument("--list", action="store_true", help="list the filled actions in the JSON")
    add_json_option(p)
    p.set_defaults(func=run)


def _summary(r: dict) -> str:
    text = (f"{r['robot']}: {r['rows']} rows in the {r['frame']} frame, grid step {r['grid_step_mm']:g} mm up to "
            f"{r['grid_max_mm']:g} mm: {r['grid_nodes']} nodes, {r['measured_nodes']} measured, {r['filled_nodes']} filled")
    return text + (f"\nwrote the filled nodes to {r['filled_csv']}" if "filled_csv" in r else "")


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    model = load_calibrated_model(args.calibration) if args.calibration else None
    twin = DataTwin(args.data, model=model, format=args.format, name=f"twin:{args.data}")
    result = twin.fill_report(list_limit=None if args.list else 0)
    if not args.list:
        result.pop("filled_actions_mm")
    if out is not None:
        filled = twin.grid.filled_nodes
        write_table(out, np.column_stack([filled, twin.forward(filled)]), action_columns(twin.rails.n_cables) + POINT_COLUMNS, overwrite=args.overwrite)
        result["filled_csv"] = str(out)
    result = {"robot": twin.name, "rows": len(twin.dataset), "frame": twin.frame, **result,
              "equal_pull_model": twin.calibration_model.to_dict()}
    return report(result, args, _summary)
