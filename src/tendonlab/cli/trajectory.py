"""``tendonlab trajectory``: make circles (from the model or from data) and lines, as CSV."""

from __future__ import annotations

from tendonlab.cli._common import (
    add_json_option,
    add_output_option,
    command_parser,
    refuse_existing,
    report,
    spec_help,
    subcommands,
)
from tendonlab.cli.numbers import POSITIVE, Number
from tendonlab.data import Dataset
from tendonlab.data.formats import FORMATS
from tendonlab.experiments.circles import circle_from_data_with_floor, circle_from_model_with_floor
from tendonlab.frames import FRAMES
from tendonlab.robots.spec import model_for
from tendonlab.trajectories import line


def register(sub) -> None:
    p = command_parser(
        sub, "trajectory",
        help="make a trajectory CSV (circle from the model or data, line)",
        description="Write the targets of a trajectory as a CSV of x,y,z (mm) with a metadata line: a circle "
                    "(thesis Algorithm 7 from a model, section 5.5 from measured data) or a line.",
        examples=[
            "tendonlab trajectory circle --out circle.csv",
            "tendonlab trajectory line --start 0 0 105 --end 20 0 100 --points 50 --out line.csv",
        ],
    )
    inner = subcommands(p, "trajectory_kind", "KIND")
    c = command_parser(
        inner, "circle",
        help="a 100-point circle in the workspace (thesis Algorithm 7 or section 5.5)",
        description=(
            "From a model (default; --model SPEC): Algorithm 7, the model's tips on the 0.5 mm canonical grid at a "
            "plane --height mm below the top of the workspace (default 8), their centre and mean radius (base frame). "
            "From --data FILE: section 5.5, measured tips within --tol of the plane at --height mm along the robot axis "
            "(default: halfway), the four extreme points, their centre and radius (the data's frame). Writes x,y,z "
            "(mm) and each point's distance to the reachable workspace of that model or data (floor_mm, the error no "
            "controller can remove), with a metadata line."
        ),
        examples=[
            "tendonlab trajectory circle --out circle.csv",
            "tendonlab trajectory circle --data measured.csv --radius-scale 0.8 --out circle.csv --json",
        ],
    )
    c.add_argument("--data", default=None, metavar="FILE", help="take the circle from this measured dataset (section 5.5)")
    c.add_argument("--format", choices=FORMATS, default=None, help="format of --data (default: from the file)")
    c.add_argument("--model", default=None, metavar="SPEC",
                   help=spec_help("without --data: the model-based robot SPEC to take the model of (default cc)"))
    c.add_argument("--height", type=Number(float), default=None,
                   help="model: plane depth below the top, mm (default 8); data: plane coordinate along the robot axis, mm")
    c.add_argument("--axis", choices=["x", "y", "z"], default=None, help="data: robot axis (default: the one the data spans least)")
    c.add_argument("--points", type=Number(int, low=2), default=100, help="points on the circle")
    c.add_argument("--step", type=POSITIVE, default=0.5, help="model: grid step, mm")
    c.add_argument("--tol", type=POSITIVE, default=None, help="plane tolerance, mm (model default step/4, data default 0.5)")
    c.add_argument("--radius-scale", type=POSITIVE, default=1.0, help="data: scale the radius (e.g. 0.8 keeps off the rim)")
    c.add_argument("--on-surface", action="store_true",
                   help="move every point onto the reachable surface (its nearest reachable point; for grid data, on the data twin)")
    add_output_option(c, metavar="FILE", help="CSV to write")
    add_json_option(c)
    c.set_defaults(func=run_circle)
    ln = command_parser(
        inner, "line",
        help="points evenly spaced on a segment",
        description="POINTS targets evenly spaced from --start to --end (mm), both included.",
        examples=["tendonlab trajectory line --start 0 0 105 --end 20 0 100 --points 50 --out line.csv"],
    )
    ln.add_argument("--start", type=Number(float), nargs=3, required=True, metavar=("X", "Y", "Z"), help="start point, mm")
    ln.add_argument("--end", type=Number(float), nargs=3, required=True, metavar=("X", "Y", "Z"), help="end point, mm")
    ln.add_argument("--points", type=Number(int, low=2), default=100, help="points")
    ln.add_argument("--frame", choices=FRAMES, default=None,
                    help="the frame of the points, recorded so that follow and predict refuse a robot or controller in another")
    add_output_option(ln, metavar="FILE", help="CSV to write")
    add_json_option(ln)
    ln.set_defaults(func=run_line)


def _summary(result: dict) -> str:
    text = f"wrote {result.get('points', '?')} targets to {result['out']}"
    if "radius_mm" in result:
        text += f": circle of radius {result['radius_mm']:.3f} mm"
    return text


def run_circle(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    if args.data is None:
        traj = circle_from_model_with_floor(
            model_for(args.model or "cc"), plane=8.0 if args.height is None else args.height, step=args.step, points=args.points,
            tol=args.tol, on_surface=args.on_surface,
        )
    elif args.model is not None:
        raise ValueError(f"--data {args.data} and --model {args.model}: a circle comes from the data or from a model, not both")
    else:
        traj = circle_from_data_with_floor(
            Dataset.load(args.data, format=args.format), height=args.height, axis=args.axis, points=args.points,
            tol=0.5 if args.tol is None else args.tol, radius_scale=args.radius_scale, on_surface=args.on_surface,
        )
    traj.save(out, overwrite=args.overwrite)
    return report({"out": str(out), "points": len(traj.points), **traj.metadata}, args, _summary)


def run_line(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    traj = line(args.start, args.end, args.points, frame=args.frame)
    traj.save(out, overwrite=args.overwrite)
    return report({"out": str(out), "points": len(traj.points), **traj.metadata}, args, _summary)
