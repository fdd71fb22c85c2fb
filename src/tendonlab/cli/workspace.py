"""``tendonlab workspace``: sample a model's workspace on Algorithm 7's grid and plot it."""

from __future__ import annotations

from pathlib import Path

from tendonlab.cli._common import (
    add_data_option,
    add_json_option,
    add_output_option,
    command_parser,
    refuse_existing,
    report,
    spec_help,
    subcommands,
)
from tendonlab.cli.numbers import FRACTION, POSITIVE, SEED
from tendonlab.data import read_dataset
from tendonlab.experiments.workspace import sample_to_folder
from tendonlab.experiments.workspace_compare import compare_workspaces, table, write_outputs
from tendonlab.kinematics.calibration import DEFAULT_HOLDOUT
from tendonlab.robots.spec import model_for


def register(sub) -> None:
    p = command_parser(
        sub, "workspace",
        help="sample the model's workspace (Algorithm 7's grid) and plot it; `workspace compare`: Experiment 2",
        description=(
            "Every combination of displacements 0..MAX at STEP on every cable, through the model; "
            "writes workspace.csv (d1..dn,x,y,z mm) and workspace.png (like thesis Fig. 4.3) to OUT. "
            "`tendonlab workspace compare` compares a measured dataset with the model (Experiment 2)."
        ),
        examples=[
            "tendonlab workspace --out workspace",
            "tendonlab workspace --model cc:cal.json --step 1 --out ws-cal --json",
        ],
    )
    p.add_argument("--model", default="cc", metavar="SPEC", help=spec_help("model to sample (default cc, the nominal model)"))
    p.add_argument("--step", type=POSITIVE, default=0.5, help="grid step, mm (default 0.5, as Algorithm 7)")
    p.add_argument("--max", type=POSITIVE, default=None, help="largest displacement, mm (default: the rail)")
    add_output_option(p, metavar="DIR", default="workspace", help="output folder")
    add_json_option(p)
    p.set_defaults(func=run)
    # ``workspace compare`` (Experiment 2); without a subcommand ``workspace`` samples as above.
    inner = subcommands(p, "workspace_command", "ACTION", required=False)
    add_compare_parser(inner)


def add_compare_parser(inner) -> None:
    """The parser of ``workspace compare``."""
    c = command_parser(
        inner, "compare",
        help="measured vs model workspace (Experiment 2, thesis Figs 6.5-6.7)",
        description=(
            "Compare a measured dataset with a model's workspace: the thesis's method (clouds aligned "
            "by their highest points, nearest-point distances; thesis 2.93 mm mean, 7.47 mm max) and "
            "per-action errors after rigid registration and after calibration (on held-out rows, "
            f"--holdout, {DEFAULT_HOLDOUT:g} by default, as in `calibrate`). Prints a table; writes "
            "workspace_compare.json, calibration.json and three PNGs to OUT."
        ),
        examples=[
            "tendonlab workspace compare --data measured.csv --out exp2",
            "tendonlab workspace compare --data measured.csv --model 'twin:measured.csv?noise=0.05' --out exp2-twin --json",
        ],
    )
    add_data_option(c, help="measured dataset (.parquet, .csv, ARM-Lab .csv/.txt)")
    c.add_argument("--model", default="cc", metavar="SPEC",
                   help=spec_help("model to compare with (default cc, the nominal model; cc:CAL.json, sim:..., twin:PATH)"))
    c.add_argument("--holdout", type=FRACTION, default=DEFAULT_HOLDOUT, help="fraction of rows kept out of the calibration")
    c.add_argument("--seed", type=SEED, default=0, help="seed of the held-out split")
    add_output_option(c, metavar="DIR", default="workspace_compare", help="output folder")
    add_json_option(c)
    c.set_defaults(func=run_compare)


def run_compare(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    dataset = read_dataset(args.data, format=args.format)
    model = model_for(args.model)  # a twin is its own noise-free map
    result = compare_workspaces(dataset, model, holdout=args.holdout, seed=args.seed)
    files = write_outputs(result, out)
    full = {**result.summary, "files": {k: str(out / v) for k, v in files.items()}}
    return report(full, args, lambda _: f"{table(result.summary)}\nwrote {', '.join(files.values())} to {out}")


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    title = f"Workspace of {args.model}, {args.step} mm grid"
    result = sample_to_folder(model_for(args.model), out, step=args.step, max_displacement=args.max, title=title)
    return report(result, args, lambda r: f"sampled {r['points']} points of {args.model} on a {args.step:g} mm grid; "
                                          f"wrote workspace.csv and workspace.png to {Path(r['out'])}")
