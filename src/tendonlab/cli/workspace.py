"""``tendonlab workspace``: sample a model's workspace on Algorithm 7's grid and plot it."""

from __future__ import annotations

from pathlib import Path

from tendonlab.cli._common import print_json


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


def model_from_spec(spec: str):
    """The kinematic model behind a model-based robot SPEC (``cc``, ``cc:FILE``, ``sim:...``)."""
    from tendonlab.robots import make_robot

    robot = make_robot(spec)
    model = getattr(robot, "model", None)
    if model is None:
        raise ValueError(f"--model {spec!r}: this robot has no kinematic model to sample")
    return model


def run(args) -> int:
    import numpy as np

    from tendonlab.data.tables import POINT_COLUMNS, action_columns, write_table
    from tendonlab.experiments.workspace import extents, plot_workspace, sample_workspace

    model = model_from_spec(args.model)
    actions, tips = sample_workspace(model, args.step, args.max)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_table(out / "workspace.csv", np.column_stack([actions, tips]), action_columns(actions.shape[1]) + POINT_COLUMNS)
    plot_workspace(tips, out / "workspace.png", title=f"Workspace of {args.model}, {args.step} mm grid")
    print_json({"points": len(tips), **extents(tips), "out": str(out)})
    return 0
