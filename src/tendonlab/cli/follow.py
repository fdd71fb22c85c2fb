"""``tendonlab follow``: Experiment 4 -- follow a trajectory with a controller on a robot."""

from __future__ import annotations

import contextlib

from tendonlab.cli._common import (
    add_config_option,
    add_json_option,
    add_output_option,
    add_progress_option,
    add_robot_options,
    command_parser,
    mm,
    refuse_existing,
    report,
    robot_from_args,
    run_folder,
)
from tendonlab.cli.predict import add_controller_option, controller_from_args
from tendonlab.control.feedback import FeedbackController, jacobian_of
from tendonlab.control.follow import follow
from tendonlab.trajectories import load_trajectory


def register(sub) -> None:
    p = command_parser(
        sub, "follow",
        help="follow a trajectory: home, command, measure for every point (Algorithm 9)",
        description=(
            "For every target of --trajectory: home the robot, measure home, let the controller reach the target "
            "(one command open loop; with --feedback K up to K corrective moves from the measured tip using the "
            "forward model's Jacobian), measure the tip. Reports mean/max/min error, the error against each "
            "target's nearest reachable point (and that distance: the floor no controller can beat), per-axis errors; "
            "--out DIR writes follow.csv, summary.json, points.json, path.png and errors.png (like Figs 6.10-6.15), "
            "log.txt and config.toml (valid input to --config). --trajectory is a table of targets, not a dataset "
            "(hence not --data)."
        ),
        examples=[
            "tendonlab follow --controller cc --robot sim:structure1 --trajectory circle.csv --out run",
            "tendonlab follow --controller model:model.safetensors --robot twin:measured.csv --trajectory circle.csv --feedback 3 --out run",
            "tendonlab follow --config run/config.toml --feedback 5 --out run-k5 --json",
        ],
    )
    add_controller_option(p)
    add_robot_options(p)
    p.add_argument("--trajectory", required=True, metavar="FILE", help="trajectory CSV (x,y,z mm), e.g. from `tendonlab trajectory`")
    p.add_argument("--feedback", type=int, default=0, metavar="K", help="up to K corrective moves per point (default 0: open loop)")
    add_output_option(p, metavar="DIR", required=False, help="run folder for the CSV, JSON, plots, log.txt and config.toml")
    add_config_option(p)
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=run)


def _summary(r: dict) -> str:
    s = r["summary"]
    text = (f"{s['controller']} on {s['robot']}: {s['points']} points, error mean {mm(s['mean_mm'])}, "
            f"max {mm(s['max_mm'])}, min {mm(s['min_mm'])}")
    if "floor_mean_mm" in s:
        text += f"\nagainst the nearest reachable points: mean {mm(s['reachable_mean_mm'])} (floor mean {mm(s['floor_mean_mm'])})"
    return text + (f"\nwrote {r['out']}" if r.get("out") else "")


def run(args) -> int:
    if args.feedback < 0:
        raise ValueError(f"--feedback {args.feedback}: must be >= 0")
    out = refuse_existing(args.out, args.overwrite)
    trajectory = load_trajectory(args.trajectory)
    folder = run_folder(args, out) if out is not None else contextlib.nullcontext({})
    with folder as settings, robot_from_args(args) as robot:
        controller = controller_from_args(args, robot=robot)
        if args.feedback:
            controller = FeedbackController(controller, jacobian_of(controller), args.feedback)
        result = follow(controller, robot, trajectory, surface="auto", progress=not args.no_progress)
        settings.update({"controller": controller.name, "robot": robot.name, "targets": len(trajectory.points)})
        if out is not None:
            result.save(out)
    full = result.to_json()
    if out is not None:
        full["out"] = str(out)
    return report(full, args, _summary)
