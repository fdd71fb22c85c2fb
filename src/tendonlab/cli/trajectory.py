"""``tendonlab trajectory``: make circles (from the model or from data) and lines, as CSV."""

from __future__ import annotations

from tendonlab.cli._common import print_json
from tendonlab.data import Dataset
from tendonlab.experiments.circles import circle_from_data_with_floor, circle_from_model_with_floor
from tendonlab.robots.spec import model_for
from tendonlab.trajectories import line


def register(sub) -> None:
    p = sub.add_parser("trajectory", help="make a trajectory CSV (circle from the model or data, line)")
    inner = p.add_subparsers(dest="trajectory_kind", metavar="KIND")
    inner.required = True
    c = inner.add_parser(
        "circle",
        help="a 100-point circle in the workspace (thesis Algorithm 7 or section 5.5)",
        description=(
            "--from model: Algorithm 7, the model's tips on the 0.5 mm canonical grid at a plane --height mm below the "
            "top of the workspace (default 8), their centre and mean radius (base frame). --from data:FILE: section "
            "5.5, measured tips within --tol of the plane at --height mm along the robot axis (default: halfway), the "
            "four extreme points, their centre and radius (the data's frame). Writes x,y,z (mm) and each point's distance to "
            "the reachable workspace of that model or data (floor_mm, the error no controller can remove), with a metadata line."
        ),
    )
    c.add_argument("--from", dest="source", default="model", metavar="model|data:FILE", help="where the circle comes from (default model)")
    c.add_argument("--height", type=float, default=None,
                   help="model: plane depth below the top, mm (default 8); data: plane coordinate along the robot axis, mm")
    c.add_argument("--axis", choices=["x", "y", "z"], default=None, help="data: robot axis (default: the one the data spans least)")
    c.add_argument("--points", type=int, default=100, help="points on the circle (default 100)")
    c.add_argument("--step", type=float, default=0.5, help="model: grid step, mm (default 0.5)")
    c.add_argument("--tol", type=float, default=None, help="plane tolerance, mm (model default step/4, data default 0.5)")
    c.add_argument("--model", default="cc", metavar="SPEC", help="model: the model-based robot SPEC to take the model of (default cc)")
    c.add_argument("--radius-scale", type=float, default=1.0, help="data: scale the radius (e.g. 0.8 keeps off the rim; default 1)")
    c.add_argument("--on-surface", action="store_true",
                   help="move every point onto the reachable surface (its nearest reachable point; for grid data, on the data twin)")
    c.add_argument("--out", required=True, metavar="FILE", help="CSV to write")
    c.add_argument("--overwrite", action="store_true", help="replace an existing file")
    c.set_defaults(func=run_circle)
    ln = inner.add_parser("line", help="points evenly spaced on a segment")
    ln.add_argument("--start", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"), help="start point, mm")
    ln.add_argument("--end", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"), help="end point, mm")
    ln.add_argument("--points", type=int, default=100, help="points (default 100)")
    ln.add_argument("--out", required=True, metavar="FILE", help="CSV to write")
    ln.add_argument("--overwrite", action="store_true", help="replace an existing file")
    ln.set_defaults(func=run_line)


def run_circle(args) -> int:
    if args.source == "model":
        traj = circle_from_model_with_floor(
            model_for(args.model), plane=8.0 if args.height is None else args.height, step=args.step, points=args.points,
            tol=args.tol, on_surface=args.on_surface,
        )
    elif args.source.startswith("data:"):
        traj = circle_from_data_with_floor(
            Dataset.load(args.source[len("data:"):]), height=args.height, axis=args.axis, points=args.points,
            tol=0.5 if args.tol is None else args.tol, radius_scale=args.radius_scale, on_surface=args.on_surface,
        )
    else:
        raise ValueError(f"--from {args.source!r}: use model or data:FILE")
    traj.save(args.out, overwrite=args.overwrite)
    print_json({"out": args.out, **traj.metadata})
    return 0


def run_line(args) -> int:
    traj = line(args.start, args.end, args.points)
    traj.save(args.out, overwrite=args.overwrite)
    print_json({"out": args.out, **traj.metadata})
    return 0
