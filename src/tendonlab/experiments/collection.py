"""Simulated dataset collection (Algorithm 6, section 5.3, Fig. 6.5) as a reproduce step.

:func:`structure1_dataset` is the one recipe of the report's simulated structure-1 dataset; the
steps that train or compare on it read it from this step (``needs=("dataset_collection",)``).
"""

from __future__ import annotations

import time

from tendonlab.control.collect import collect
from tendonlab.data import Dataset
from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult
from tendonlab.experiments.workspace import extents
from tendonlab.kinematics.grid import action_grid
from tendonlab.plotting import views
from tendonlab.robots import make_robot

#: The file of the structure-1 dataset in the report folder.
STRUCTURE1_FILE = "dataset_sim_structure1.parquet"


def structure1_step(ctx: Context) -> float:
    """The grid step of the report's structure-1 dataset: 0.5 mm quick, else 0.1 mm (the thesis's).

    Examples
    --------
    >>> from pathlib import Path
    >>> structure1_step(Context(out=Path("report"), quick=True)), structure1_step(Context(out=Path("report")))
    (0.5, 0.1)
    """
    return 0.5 if ctx.quick else 0.1


def structure1_dataset(ctx: Context) -> Dataset:
    """Collect the simulated structure-1 dataset (Algorithm 6): every canonical action of the
    0..10 mm grid at :func:`structure1_step`, seeded by ``ctx.seed``; written to
    :data:`STRUCTURE1_FILE` in the report folder (replacing an earlier run's) and returned:
    actions ``(N, 3)`` mm, tips ``(N, 3)`` mm, base frame.

    Examples
    --------
    The quick run's dataset (0.5 mm grid: 1261 moves) in the current folder:

    >>> from pathlib import Path
    >>> data = structure1_dataset(Context(out=Path("."), quick=True, progress=False))
    >>> data.actions.shape, data.tips.shape, data.frame, Path(STRUCTURE1_FILE).is_file()
    ((1261, 3), (1261, 3), 'base', True)
    """
    out = ctx.path(STRUCTURE1_FILE)
    if out.exists():
        out.unlink()  # the report folder is ours: a rerun replaces its own dataset
    with make_robot("sim:structure1", seed=ctx.seed) as robot:
        return collect(robot, out, step=structure1_step(ctx), metadata={"robot_spec": "sim:structure1"}, seed=ctx.seed, progress=ctx.progress)


def _run(ctx: Context) -> StepResult:
    step = structure1_step(ctx)
    out = ctx.path(STRUCTURE1_FILE)
    started = time.perf_counter()
    dataset = structure1_dataset(ctx)
    seconds = time.perf_counter() - started
    views(
        ctx.path("fig6_5_collected_workspace.png"),
        [(dataset.tips, "", {"c": dataset.tips[:, 2], "cmap": "viridis", "s": 1.5})],
        title=f"Collected workspace, simulated structure 1 ({len(dataset):,} moves, seed {ctx.seed})",
        colourbar="z [mm]", frame="base frame",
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


REPRODUCE = Step(key="dataset_collection", title="Dataset collection (Algorithm 6, section 5.3)", run=_run)
