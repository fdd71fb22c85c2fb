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
from tendonlab.cli.numbers import COUNT, NONNEGATIVE, NONNEGATIVE_COUNT
from tendonlab.cli.predict import add_controller_option, controller_from_args
from tendonlab.control.feedback import FeedbackController, jacobian_of
from tendonlab.control.follow import follow
from tendonlab.trajectories import load_trajectory


def register(sub) -> None:
    p = command_parser(
        sub, "follow",
        help="follow a trajectory: home, command, measure for every point (Algorithm 9), or continuously",
        description=(
            "For every target of --trajectory: home the robot, measure home, let the controller reach the target "
            "(one command open loop; with --feedback K up to K corrective moves from the measured tip using the "
            "forward model's Jacobian, accounting for the tracker's noise), measure the tip. --continuous moves from "
            "point to point without homing. --frames N averages N tracker frames per measurement. Reports the "
            "measured error (what the tracker saw, its noise included) and, on simulated robots and data twins, "
            "the true error (the noise-free tip), kept apart; the error against each target's nearest reachable "
            "point (and that distance: the floor no controller can beat), per-axis errors and the wall time per "
            "point; --out DIR writes follow.csv, summary.json, points.json, path.png and errors.png (like Figs "
            "6.10-6.15), log.txt and config.toml (valid input to --config). --trajectory is a table of targets, "
            "not a dataset (hence not --data)."
        ),
        examples=[
            "tendonlab follow --controller cc --robot sim:structure1 --trajectory circle.csv --out run",
            "tendonlab follow --controller model:model.safetensors --robot 'twin:measured.csv?noise=0.1' --trajectory on.csv "
            "--feedback 3 --frames 16 --out run",
            "tendonlab follow --controller cc:cal.json --robot bench:socket://127.0.0.1:5020 --tracker 'natnet:127.0.0.1?noise=0.1' "
            "--trajectory on.csv --continuous --feedback 3 --frames 16",
            "tendonlab follow --config run/config.toml --feedback 5 --out run-k5 --json",
        ],
    )
    add_controller_option(p)
    add_robot_options(p)
    p.add_argument("--trajectory", required=True, metavar="FILE", help="trajectory CSV (x,y,z mm), e.g. from `tendonlab trajectory`")
    p.add_argument("--feedback", type=NONNEGATIVE_COUNT, default=0, metavar="K", help="up to K corrective moves per point (default 0: open loop)")
    p.add_argument("--frames", type=COUNT, default=None, metavar="N",
                   help="tracker frames averaged per measurement (default: the robot's own, 1; a bench: its tracker's average)")
    p.add_argument("--noise", type=NONNEGATIVE, default=None, metavar="MM",
                   help="the tracker's per-axis noise in one frame, mm, for --feedback (default: the robot's own; "
                        "0 for a bench tracker given no noise=)")
    p.add_argument("--continuous", action="store_true",
                   help="move from point to point without homing (the robot stays at the last point)")
    add_output_option(p, metavar="DIR", required=False, help="run folder for the CSV, JSON, plots, log.txt and config.toml")
    add_config_option(p)
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=run)


def _stats(label: str, s: dict) -> str:
    return f"{label} mean {mm(s['mean_mm'])}, p95 {mm(s['p95_mm'])}, max {mm(s['max_mm'])}, min {mm(s['min_mm'])}"


def _summary(r: dict) -> str:
    s = r["summary"]
    frames = s.get("frames_per_measurement")
    lines = [f"{s['controller']} on {s['robot']}: {s['points']} points, {s.get('mode', 'batched on the model')}"
             + (f", {frames} frame{'s' if frames != 1 else ''} per measurement" if frames else "")]
    lines.append(_stats("measured error (tracker, its noise included):", s["measured_error"]))
    if s["true_error"] is not None:
        lines.append(_stats("true error (noise-free tip):", s["true_error"]))
    else:
        lines.append("true error: not known on this robot (no ground truth)")
    if "floor_mean_mm" in s:
        lines.append(f"against the nearest reachable points: measured mean {mm(s['measured_error']['reachable_mean_mm'])} "
                     f"(floor mean {mm(s['floor_mean_mm'])})")
    timing = f"{s['moves_per_point_mean']:.2f} moves per point, {s['seconds']:.2f} s"
    if "seconds_per_point_mean" in s:
        timing += f" ({s['seconds_per_point_mean']:.3f} s per point, max {s['seconds_per_point_max']:.3f})"
    lines.append(timing)
    return "\n".join(lines) + (f"\nwrote {r['out']}" if r.get("out") else "")


def run(args) -> int:
    if args.feedback < 0:
        raise ValueError(f"--feedback {args.feedback}: must be >= 0")
    if args.frames is not None and args.frames < 1:
        raise ValueError(f"--frames {args.frames}: must be a whole number of frames >= 1")
    if args.noise is not None and not args.noise >= 0:
        raise ValueError(f"--noise {args.noise}: must be a number of mm >= 0")
    if args.noise is not None and not args.feedback:
        raise ValueError("--noise: only --feedback K uses the tracker's noise; add --feedback")
    out = refuse_existing(args.out, args.overwrite)
    trajectory = load_trajectory(args.trajectory)
    folder = run_folder(args, out) if out is not None else contextlib.nullcontext({})
    with folder as settings, robot_from_args(args) as robot:
        controller = controller_from_args(args, robot=robot)
        if args.feedback:
            controller = FeedbackController(controller, jacobian_of(controller), args.feedback, noise=args.noise)
        result = follow(controller, robot, trajectory, surface="auto", progress=not args.no_progress,
                        continuous=args.continuous, frames=args.frames)
        settings.update({"controller": controller.name, "robot": robot.name, "targets": len(trajectory.points)})
        if out is not None:
            result.save(out)
    full = result.to_json()
    if out is not None:
        full["out"] = str(out)
    return report(full, args, _summary)
