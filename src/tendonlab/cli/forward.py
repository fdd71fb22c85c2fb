"""``tendonlab forward``: tip positions for a file of displacements on any robot."""

from __future__ import annotations

from tendonlab.cli._common import add_robot_options, robot_from_args
from tendonlab.control.collect import run_actions
from tendonlab.data.tables import POINT_COLUMNS, action_columns, read_table, write_table


def register(sub) -> None:
    p = sub.add_parser(
        "forward",
        help="tip positions (x,y,z mm) for a CSV of displacements (d1,d2,d3 mm) on a robot",
        description="Home, move, measure for each row of ACTIONS; writes x,y,z (mm) with a header.",
    )
    add_robot_options(p)
    p.add_argument("--actions", required=True, help="CSV of displacements d1..dn in mm, header optional")
    p.add_argument("--out", required=True, help="CSV to write: x,y,z in mm, one row per action")
    p.add_argument("--no-home", action="store_true", help="do not home between moves")
    p.set_defaults(func=run)


def run(args) -> int:
    with robot_from_args(args) as robot:
        actions = read_table(args.actions, action_columns(robot.n_cables))
        tips = run_actions(robot, actions, home_each=not args.no_home, progress=len(actions) > 1000)
    write_table(args.out, tips, POINT_COLUMNS)
    print(f"wrote {len(tips)} tip positions to {args.out}")
    return 0
