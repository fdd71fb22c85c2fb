"""``tendonlab repeatability``: Experiment 1 (homing and shape after homing) on any robot."""

from __future__ import annotations

from tendonlab.cli._common import (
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
from tendonlab.cli.numbers import COUNT, POSITIVE
from tendonlab.experiments.repeatability import run_to_folder


def register(sub) -> None:
    p = command_parser(
        sub, "repeatability",
        help="Experiment 1: homing error after random moves, shape at home after up/down/left/right",
        description=(
            "Thesis section 6.1. Part 1: from the straight home, MOVES random canonical moves each "
            "followed by home; the tip measured at each home; errors to the first home (mean, max, "
            "min) and the plot of Figs 6.1-6.3. Part 2 (unless --no-shape): up, down, left, right, each "
            "followed by home, the backbone markers measured at home; mean distance of the shape from "
            "the straight line (Table 6.1, Fig. 6.4). Writes results.json, config.json, PNGs, log.txt and "
            "config.toml to OUT. A robot without backbone markers (a data twin) needs --no-shape."
        ),
        examples=[
            "tendonlab repeatability --robot sim:structure1 --out exp1",
            "tendonlab repeatability --robot twin:measured.csv --no-shape --moves 50 --out exp1-twin --json",
        ],
    )
    add_robot_options(p)
    p.add_argument("--moves", type=COUNT, default=100, help="random moves of part 1")
    p.add_argument("--amplitude", type=POSITIVE, default=None, help="pull of the shape motions, mm (default: the rail)")
    p.add_argument("--no-shape", action="store_true", help="skip part 2 (a robot without backbone markers)")
    add_output_option(p, metavar="DIR", help="run folder for results.json, config.json and the figures")
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=run)


def _summary(r: dict) -> str:
    h = r["homing"]
    text = f"homing over {h['moves']} moves: mean {mm(h['mean_mm'])}, max {mm(h['max_mm'])}, min {mm(h['min_mm'])}"
    if "shape" in r:
        shape = ", ".join(f"{k} {v:.3f}" for k, v in r["shape"]["mean_distance_mm"].items())
        text += f"\nshape at home, mean distance from the straight line (mm): {shape}"
    return text + f"\nwrote {r['out']}"


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    if args.moves < 1:
        raise ValueError(f"--moves must be >= 1, got {args.moves}")
    with run_folder(args, out):
        result = run_to_folder(
            lambda: robot_from_args(args), out, label=args.robot, moves=args.moves, seed=args.seed,
            shape=not args.no_shape, amplitude=args.amplitude, progress=not args.no_progress,
            config={"command": "repeatability", "robot": args.robot, "tracker": args.tracker}, overwrite=args.overwrite,
        )
    return report(result, args, _summary)
