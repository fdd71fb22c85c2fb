"""Simulated dataset collection (Algorithm 6, section 5.3, Fig. 6.5) as a reproduce step."""

from __future__ import annotations

import time

from tendonlab.control.collect import collect
from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult
from tendonlab.experiments.workspace import extents
from tendonlab.kinematics.grid import action_grid
from tendonlab.plotting import scatter3d


def _run(ctx: Context) -> StepResult:
    from tendonlab.robots import make_robot

    step = 0.5 if ctx.quick else 0.1
    out = ctx.path("dataset_sim_structure1.parquet")
    if out.exists():
        out.unlink()  # the report folder is ours: a rerun replaces its own dataset
    robot = make_robot("sim:structure1", seed=ctx.seed)
    started = time.perf_counter()
    with robot:
        dataset = collect(robot, out, step=step, metadata={"robot_spec": "sim:structure1"}, progress=ctx.progress)
    seconds = time.perf_counter() - started
    scatter3d(
        ctx.path("fig6_5_collected_workspace.png"),
        [(dataset.tips, "", {"c": dataset.tips[:, 2], "cmap": "plasma", "s": 1})],
        title="Collected workspace, simulated structure 1",
    )
    ext = extents(dataset.tips)
    metrics = {
        "robot": "sim:structure1",
        "step_mm": step,
        "moves": len(dataset),
        "expected_moves": int(len(action_grid(3, step, 10.0))),
        "collection_s": round(seconds, 3),
        "moves_per_s": round(len(dataset) / seconds, 1),
        "dataset": out.name,
        **ext,
    }
    rows = [
        Row("moves (one cable at zero, 0..10 mm)", len(dataset), "30,301 (0.1 mm); ~30,000 measured", "", f"step {step} mm"),
        Row("collection time", seconds, "", "s", "simulated, with homing and measurement"),
    ]
    figs = [Figure("fig6_5_collected_workspace.png", "Workspace collected on simulated structure 1", "Fig. 6.5")]
    return StepResult(metrics, rows, figs, artifacts={"dataset": dataset, "dataset_path": out})


REPRODUCE = Step(key="dataset_collection", title="Dataset collection (Algorithm 6, section 5.3)", order=20, run=_run)
