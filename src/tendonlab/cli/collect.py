"""``tendonlab collect``: Algorithm 6, every action with at least one cable at zero, resumable."""

from __future__ import annotations

from tendonlab.cli._common import add_robot_options, robot_from_args
from tendonlab.control.collect import collect


def register(sub) -> None:
    p = sub.add_parser(
        "collect",
        help="collect a dataset: home, move, measure for every grid action (resumable)",
        description=(
            "Drive a robot through every combination of displacements 0..MAX at STEP with at least "
            "one cable at zero (30,301 moves for 0.1 mm / 10 mm), homing before each move and "
            "measuring after it. Rows are flushed to OUT.partial as they are measured; run the same "
            "command again after a crash and it resumes where it stopped; the whole journal is checked "
            "first, and a run of other settings (robot, --seed, --step, --max) is refused."
        ),
    )
    add_robot_options(p)
    p.add_argument("--out", required=True, help="dataset file to write: .parquet or .csv (never overwritten)")
    p.add_argument("--step", type=float, default=0.1, help="grid step, mm (default 0.1)")
    p.add_argument("--max", type=float, default=None, help="largest displacement, mm (default: the robot's rail)")
    p.add_argument(
        "--repair",
        action="store_true",
        help="truncate a damaged journal (OUT.partial) to its last good line; the rows dropped are measured again",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    robot = robot_from_args(args)  # collect connects it once the output and its journal are checked
    try:
        dataset = collect(
            robot,
            args.out,
            step=args.step,
            max_displacement=args.max,
            metadata={"robot_spec": args.robot, "seed": args.seed},
            seed=args.seed,
            progress=not args.no_progress,
            repair=args.repair,
        )
    finally:
        robot.close()
    print(f"wrote {len(dataset)} rows to {args.out}")
    return 0
