"""``tendonlab repeatability``: Experiment 1 (homing and shape after homing) on any robot."""

from __future__ import annotations

from pathlib import Path

from tendonlab.cli._common import add_robot_options, print_json, robot_from_args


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
    from tendonlab._version import __version__
    from tendonlab.data import now_iso
    from tendonlab.experiments.repeatability import plot_homing, plot_shapes, run_experiment, write_results

    out = Path(args.out)
    if (out / "results.json").exists():
        raise ValueError(f"{out}/results.json exists; repeatability refuses to overwrite a run: choose another --out")
    if args.moves < 1:
        raise ValueError(f"--moves must be >= 1, got {args.moves}")
    homing, shape = run_experiment(
        lambda: robot_from_args(args), moves=args.moves, seed=args.seed, shape=not args.no_shape,
        progress=not args.no_progress, amplitude=args.amplitude,
    )
    config = {
        "command": "repeatability", "robot": args.robot, "tracker": args.tracker, "seed": args.seed,
        "moves": args.moves, "amplitude_mm": args.amplitude, "shape": not args.no_shape,
        "tendonlab": __version__, "started": now_iso(),
    }
    results = write_results(out, homing, shape, config)
    plot_homing(homing, out / "homing.png", title=f"Homing of {args.robot} ({args.moves} moves)")
    summary = {"homing": homing.summary()}
    if shape is not None:
        plot_shapes({args.robot: shape}, out / "shapes.png", title=f"Shapes of {args.robot} at home")
        summary["shape"] = {k: v for k, v in results["shape"].items() if k in ("mean_distance_mm", "max_distance_mm", "average_mm")}
    summary["out"] = str(out)
    print_json(summary)
    return 0
