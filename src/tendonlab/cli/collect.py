"""``tendonlab collect``: Algorithm 6, every action with at least one cable at zero, resumable."""

from __future__ import annotations

from pathlib import Path

from tendonlab.cli._common import (
    add_config_option,
    add_json_option,
    add_output_option,
    add_progress_option,
    add_robot_options,
    command_parser,
    refuse_existing,
    report,
    robot_from_args,
    run_folder,
)
from tendonlab.cli.numbers import COUNT, NONNEGATIVE_COUNT, POSITIVE
from tendonlab.control.collect import collect
from tendonlab.control.journal import journal_path
from tendonlab.data.tables import action_columns, read_table
from tendonlab.kinematics.grid import action_grid, spread_indices


def register(sub) -> None:
    p = command_parser(
        sub, "collect",
        help="collect a dataset: home, move, measure for every grid action (resumable)",
        description=(
            "Drive a robot through every combination of displacements 0..MAX at STEP with at least "
            "one cable at zero (30,301 moves for 0.1 mm / 10 mm), homing before each move and "
            "measuring after it. Rows are flushed to OUT.partial as they are measured; run the same "
            "command again after a crash or Ctrl-C and it resumes where it stopped (and says how many "
            "rows were done); the whole journal is checked first, and a run of other settings (robot, "
            "--seed, --step, --max) is refused. The run folder (default OUT with .run for its suffix) "
            "gets log.txt and config.toml (valid input to --config)."
        ),
        examples=[
            "tendonlab collect --robot sim:structure1 --step 1 --out d.parquet",
            "tendonlab -v collect --robot 'bench:socket://127.0.0.1:5020?retries=8' --tracker natnet:127.0.0.1 --out bench.parquet",
            "tendonlab collect --config d.run/config.toml --out d2.parquet",
            "tendonlab collect --robot sim:two-segment --actions least.csv --out least.parquet",
            "tendonlab collect --robot sim:structure1 --spread 100 --out few.parquet",
        ],
    )
    add_robot_options(p)
    add_output_option(p, metavar="FILE", help="dataset file to write: .parquet or .csv")
    p.add_argument("--run-dir", metavar="DIR", default=None, help="run folder for log.txt and config.toml (default: OUT with .run for its suffix)")
    p.add_argument("--step", type=POSITIVE, default=0.1, help="grid step, mm")
    p.add_argument("--max", type=POSITIVE, default=None, help="largest displacement, mm (default: the robot's rail)")
    p.add_argument("--actions", metavar="FILE", default=None,
                   help="collect these commands instead of the grid: CSV d1..dn (mm, one column per cable), e.g. the "
                        "least-pull commands of tendonlab predict --controller pcc for a multi-segment robot")
    p.add_argument("--spread", type=COUNT, default=None, metavar="K",
                   help="collect only K commands of the grid, spread over it as evenly as possible (farthest-point "
                        "choice, seeded by --seed): a few well-spread rows train a residual model best")
    p.add_argument(
        "--repair",
        action="store_true",
        help="truncate a damaged journal (OUT.partial) to its last good line; the rows dropped are measured again",
    )
    p.add_argument(
        "--markers", type=NONNEGATIVE_COUNT, default=0, metavar="K",
        help="also record K backbone markers after each move (columns m1_x..mK_z; default 0: none)",
    )
    p.add_argument(
        "--no-home-tip", action="store_true",
        help="do not measure the tip at home before each move (the home_x/y/z columns; one measurement fewer per row)",
    )
    add_config_option(p)
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    run_dir = Path(args.run_dir) if args.run_dir else out.with_suffix(".run")
    resuming = journal_path(out).exists()
    robot = robot_from_args(args)  # collect connects it once the output and its journal are checked
    try:
        actions = read_table(args.actions, action_columns(robot.n_cables)) if args.actions else None
        if args.spread is not None:
            actions = spread_actions(robot, args, actions)
        with run_folder(args, run_dir, append=resuming) as settings:
            dataset = collect(
                robot,
                out,
                step=args.step,
                max_displacement=args.max,
                actions=actions,
                metadata={"robot_spec": args.robot, "seed": args.seed, **({"actions_file": args.actions} if args.actions else {}),
                          **({"spread": args.spread} if args.spread is not None else {})},
                seed=args.seed,
                progress=not args.no_progress,
                repair=args.repair,
                overwrite=args.overwrite,
                measure_home=not args.no_home_tip,
                markers=args.markers,
            )
            settings["collection"] = dataset.metadata.get("collection", {})
    finally:
        robot.close()
    result = {"out": str(out), "rows": len(dataset), "run_dir": str(run_dir), "metadata": dataset.metadata}
    return report(result, args, f"wrote {len(dataset)} rows to {out} (log and config in {run_dir})")


def spread_actions(robot, args, actions):
    """``--spread K``: K commands of ``actions`` (or of the grid at ``--step``/``--max``) spread
    over them by :func:`~tendonlab.kinematics.grid.spread_indices`."""
    if actions is None:
        limit = robot.rails.max_displacement if args.max is None else args.max
        actions = action_grid(robot.n_cables, args.step, limit)
    if not 1 <= args.spread <= len(actions):
        raise ValueError(f"--spread {args.spread}: must be 1..{len(actions)} (the commands to choose from)")
    return actions[spread_indices(actions, args.spread, seed=args.seed)]
