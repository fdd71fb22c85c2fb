"""``tendonlab follow``: Experiment 4 -- follow a trajectory with a controller on a robot."""

from __future__ import annotations

from tendonlab.cli._common import add_robot_options, print_json, robot_from_args
from tendonlab.cli.predict import add_controller_option, controller_from_args
from tendonlab.control.feedback import FeedbackController, jacobian_of
from tendonlab.control.follow import follow
from tendonlab.trajectories import load_trajectory


def register(sub) -> None:
    p = sub.add_parser(
        "follow",
        help="follow a trajectory: home, command, measure for every point (Algorithm 9)",
        description=(
            "For every target of --trajectory: home the robot, measure home, let the controller reach the target "
            "(one command open loop; with --feedback K up to K corrective moves from the measured tip using the "
            "forward model's Jacobian), measure the tip. Reports mean/max/min error, the error against each "
            "target's nearest reachable point (and that distance: the floor no controller can beat), per-axis errors; "
            "--out DIR writes follow.csv, summary.json, points.json, path.png and errors.png (like Figs 6.10-6.15)."
        ),
    )
    add_controller_option(p)
    add_robot_options(p)
    p.add_argument("--trajectory", required=True, metavar="FILE", help="trajectory CSV (x,y,z mm), e.g. from `tendonlab trajectory`")
    p.add_argument("--feedback", type=int, default=0, metavar="K", help="up to K corrective moves per point (default 0: open loop)")
    p.add_argument("--out", metavar="DIR", default=None, help="folder for the CSV, JSON and plots")
    p.add_argument("--json", action="store_true", help="print one JSON object: summary and, per point, target, commands and tip")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.feedback < 0:
        raise ValueError(f"--feedback {args.feedback}: must be >= 0")
    trajectory = load_trajectory(args.trajectory)
    with robot_from_args(args) as robot:
        controller = controller_from_args(args, robot=robot)
        if args.feedback:
            controller = FeedbackController(controller, jacobian_of(controller), args.feedback)
        result = follow(controller, robot, trajectory, surface="auto", progress=not args.no_progress and not args.json)
    if args.out:
        result.save(args.out)
    if args.json:
        print_json(result.to_json())
    else:
        print_json({**result.summary(), **({"out": args.out} if args.out else {})})
    return 0
