"""``tendonlab repeatability``: Experiment 1 (homing and shape after homing) on any robot."""

from __future__ import annotations

from pathlib import Path

from tendonlab.cli._common import add_robot_options, print_json, robot_from_args
from tendonlab.experiments.repeatability import run_to_folder


def register(sub) -> None:
    p = sub.add_parser(
        "repeatability",
        help="Experiment 1: homing error after random moves, shape at home after up/down/left/right",
        description=(
            "Thesis section 6.1. Part 1: from the straight home, MOVES random canonical moves each "
            "followed by home; the tip measured at each home; errors to the first home (mean, max, "
            "min) and the plot of Figs 6.1-6.3. Part 2 (unless --no-shape): up, down, left, right, each "
            "followed by home, the backbone markers measured at home; mean distance of the shape from "
            "the straight line (Table 6.1, Fig. 6.4). Writes results.json, config.json and PNGs to OUT."
        ),
    )
    add_robot_options(p)
    p.add_argument("--moves", type=int, default=100, help="random moves of part 1 (default 100)")
    p.add_argument("--amplitude", type=float, default=None, help="pull of the shape motions, mm (default: the rail)")
    p.add_argument("--no-shape", action="store_true", help="skip part 2 (a robot without backbone markers)")
    p.add_argument("--out", required=True, help="run folder for results.json, config.json and the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    out = Path(args.out)
    if (out / "results.json").exists():
        raise ValueError(f"{out}/results.json exists; repeatability refuses to overwrite a run: choose another --out")
    if args.moves < 1:
        raise ValueError(f"--moves must be >= 1, got {args.moves}")
    print_json(run_to_folder(
        lambda: robot_from_args(args), out, label=args.robot, moves=args.moves, seed=args.seed,
        shape=not args.no_shape, amplitude=args.amplitude, progress=not args.no_progress,
        config={"command": "repeatability", "robot": args.robot, "tracker": args.tracker},
    ))
    return 0
