"""``tendonlab workspace``: sample a model's workspace on Algorithm 7's grid and plot it."""

from __future__ import annotations

from pathlib import Path

from tendonlab.cli._common import print_json
from tendonlab.data import read_dataset
from tendonlab.data.formats import FORMATS
from tendonlab.experiments.workspace import sample_to_folder
from tendonlab.experiments.workspace_compare import compare_workspaces, table, write_outputs
from tendonlab.robots.spec import model_for


def register(sub) -> None:
    p = sub.add_parser(
        "workspace",
        help="sample the model's workspace (Algorithm 7's grid) and plot it",
        description=(
            "Every combination of displacements 0..MAX at STEP on every cable, through the model; "
            "writes workspace.csv (d1..dn,x,y,z mm) and workspace.png (like thesis Fig. 4.3) to OUT."
        ),
    )
    p.add_argument("--model", default="cc", metavar="SPEC", help="model to sample (default cc, the nominal model)")
    p.add_argument("--step", type=float, default=0.5, help="grid step, mm (default 0.5, as Algorithm 7)")
    p.add_argument("--max", type=float, default=None, help="largest displacement, mm (default: the rail)")
    p.add_argument("--out", default="workspace", help="output folder (default ./workspace)")
    p.set_defaults(func=run)
    p.set_defaults(workspace_parser=p)
    # ``workspace compare`` (Experiment 2); without a subcommand ``workspace`` samples as above.
    inner = p.add_subparsers(dest="workspace_command", metavar="ACTION")
    add_compare_parser(inner)


def add_compare_parser(inner) -> None:
    c = inner.add_parser(
        "compare",
        help="measured vs model workspace (Experiment 2, thesis Figs 6.5-6.7)",
        description=(
            "Compare a measured dataset with a model's workspace: the thesis's method (clouds aligned "
            "by their highest points, nearest-point distances; thesis 2.93 mm mean, 7.47 mm max) and "
            "per-action errors after rigid registration and after calibration (on held-out rows). "
            "Writes workspace_compare.json, calibration.json and three PNGs to OUT."
        ),
    )
    c.add_argument("--data", required=True, metavar="FILE", help="measured dataset (.parquet, .csv, ARM-Lab .csv/.txt)")
    c.add_argument("--format", choices=FORMATS, default=None, help="format of FILE (default: from the file)")
    c.add_argument("--model", default="cc", metavar="SPEC", help="model to compare with (default cc, the nominal model; cc:CAL.json, sim:..., twin:PATH)")
    c.add_argument("--holdout", type=float, default=0.1, help="fraction of rows kept out of the calibration (default 0.1)")
    c.add_argument("--seed", type=int, default=0, help="seed of the held-out split (default 0)")
    c.add_argument("--out", default="workspace_compare", help="output folder (default ./workspace_compare)")
    c.add_argument("--json", action="store_true", help="print the full JSON summary instead of a table")
    c.set_defaults(func=run_compare)


def run_compare(args) -> int:
    dataset = read_dataset(args.data, format=args.format)
    model = model_for(args.model)  # a twin is its own noise-free map
    result = compare_workspaces(dataset, model, holdout=args.holdout, seed=args.seed)
    files = write_outputs(result, args.out)
    if args.json:
        print_json({**result.summary, "files": {k: str(Path(args.out) / v) for k, v in files.items()}})
    else:
        print(table(result.summary))
        print(f"wrote {', '.join(files.values())} to {args.out}")
    return 0


def run(args) -> int:
    title = f"Workspace of {args.model}, {args.step} mm grid"
    print_json(sample_to_folder(model_for(args.model), args.out, step=args.step, max_displacement=args.max, title=title))
    return 0
