"""``tendonlab forward``: tip positions for a file of displacements on any robot."""

from __future__ import annotations

from tendonlab.cli._common import (
    add_json_option,
    add_output_option,
    add_progress_option,
    add_robot_options,
    command_parser,
    refuse_existing,
    report,
    robot_from_args,
)
from tendonlab.control.collect import run_actions
from tendonlab.data.tables import POINT_COLUMNS, action_columns, read_table, write_table


def register(sub) -> None:
    p = command_parser(
        sub, "forward",
        help="tip positions (x,y,z mm) for a CSV of displacements (d1..dn mm) on a robot",
        description=(
            "Home, move, measure for each row of --actions (a CSV of displacements, not a dataset: "
            "hence not --data); writes x,y,z (mm) with a header, one row per action."
        ),
        examples=[
            "tendonlab forward --robot cc --actions actions.csv --out tips.csv",
            "tendonlab forward --robot sim:structure1 --seed 3 --actions actions.csv --out tips.csv --json",
        ],
    )
    add_robot_options(p)
    p.add_argument("--actions", required=True, metavar="FILE", help="CSV of displacements d1..dn in mm, header optional")
    add_output_option(p, metavar="FILE", help="CSV to write: x,y,z in mm, one row per action")
    p.add_argument("--no-home", action="store_true", help="do not home between moves")
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    with robot_from_args(args) as robot:
        actions = read_table(args.actions, action_columns(robot.n_cables))
        tips = run_actions(robot, actions, home_each=not args.no_home, progress=not args.no_progress)
        name = robot.name
    write_table(out, tips, POINT_COLUMNS, overwrite=args.overwrite)
    result = {"robot": name, "actions": len(actions), "out": str(out), "tips_mm": tips.tolist()}
    return report(result, args, f"wrote {len(tips)} tip positions to {out}")
