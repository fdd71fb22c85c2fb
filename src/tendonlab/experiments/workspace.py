"""The model's workspace on Algorithm 7's grid (thesis Fig. 4.3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tendonlab.data.tables import POINT_COLUMNS, action_columns, write_table
from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.grid import action_grid
from tendonlab.plotting import short_label, views


def sample_workspace(model: ForwardMap, step: float = 0.5, max_displacement: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(actions, tips)`` of the model on the full grid: ``(N, n)`` and ``(N, 3)`` mm.

    Every combination of ``0, step, ..., max_displacement`` (default the model's rail) on every
    cable (Algorithm 7's grid, not only the canonical one).

    Examples
    --------
    >>> actions, tips = sample_workspace(ConstantCurvature(), step=5.0)    # 3 values on 3 cables
    >>> actions.shape, tips.shape, tips[0].tolist()
    ((27, 3), (27, 3), [0.0, 0.0, 110.0])
    """
    limit = model.rails.max_displacement if max_displacement is None else max_displacement
    actions = action_grid(model.rails.n_cables, step, limit, canonical=False)
    return actions, model.forward(actions)


def extents(points: np.ndarray) -> dict:
    """Per-axis ``min_mm``, ``max_mm`` and ``span_mm`` of points ``(N, 3)`` mm (rounded to um).

    Examples
    --------
    >>> extents(np.array([[0.0, 0.0, 100.0], [1.0, -2.0, 110.0]]))
    {'min_mm': [0.0, -2.0, 100.0], 'max_mm': [1.0, 0.0, 110.0], 'span_mm': [1.0, 2.0, 10.0]}
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    return {"min_mm": lo.round(3).tolist(), "max_mm": hi.round(3).tolist(), "span_mm": (hi - lo).round(3).tolist()}


def plot_workspace(points: np.ndarray, path, title: str = "Workspace of the constant-curvature model", *, frame: str = "base frame") -> Path:
    """The workspace tips ``(N, 3)`` mm as equal-aspect top and side views in ``frame``,
    coloured by z with its colourbar; saved as a PNG at ``path``.

    Examples
    --------
    >>> _, tips = sample_workspace(ConstantCurvature(), step=2.5)
    >>> path = plot_workspace(tips, "workspace.png")
    >>> path.name, path.stat().st_size > 0
    ('workspace.png', True)
    """
    return views(path, [(points, "", {"c": points[:, 2], "cmap": "viridis", "s": 1.5})], title=short_label(title),
                 colourbar="z [mm]", frame=frame)


def sample_to_folder(model: ForwardMap, out, *, step: float = 0.5, max_displacement: float | None = None, title: str = "") -> dict:
    """:func:`sample_workspace` written to the folder ``out``: ``workspace.csv`` (``d1..dn,x,y,z``
    mm, the model's frame) and ``workspace.png`` (:func:`plot_workspace`, titled ``title``; a
    calibrated model's tips drawn in its base frame). Returns the number of
    ``points``, their :func:`extents` and ``out``.

    Examples
    --------
    >>> summary = sample_to_folder(ConstantCurvature(), "workspace", step=2.5)
    >>> summary["points"], summary["span_mm"]
    (125, [108.357, 120.45, 34.675])
    >>> sorted(p.name for p in Path("workspace").iterdir())
    ['workspace.csv', 'workspace.png']
    """
    actions, tips = sample_workspace(model, step, max_displacement)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_table(out / "workspace.csv", np.column_stack([actions, tips]), action_columns(actions.shape[1]) + POINT_COLUMNS)
    if hasattr(model, "to_base"):  # a calibrated model answers in the tracker frame: draw in the robot's
        plot_workspace(model.to_base(tips), out / "workspace.png", title=title, frame="base frame (calibrated registration)")
    else:
        plot_workspace(tips, out / "workspace.png", title=title, frame=f"{getattr(model, 'frame', 'base')} frame")
    return {"points": len(tips), **extents(tips), "out": str(out)}


def _run(ctx: Context) -> StepResult:
    model = ConstantCurvature()
    actions, tips = sample_workspace(model, step=0.5)
    plot_workspace(tips, ctx.path("fig4_3_model_workspace.png"))
    ext = extents(tips)
    metrics = {"grid_step_mm": 0.5, "points": int(len(tips)), **ext, "model": model.to_dict()}
    rows = [
        Row("grid points (0..10 mm at 0.5 mm, 3 cables)", len(tips), 21**3, ""),
        Row("workspace span x", ext["span_mm"][0], "", "mm"),
        Row("workspace span y", ext["span_mm"][1], "", "mm"),
        Row("workspace span z", ext["span_mm"][2], "", "mm"),
    ]
    figs = [Figure("fig4_3_model_workspace.png", "Workspace of the constant-curvature model on the 0.5 mm grid", "Fig. 4.3")]
    return StepResult(metrics, rows, figs, artifacts={"model_tips": tips})


REPRODUCE = Step(key="model_workspace", title="Model workspace (section 4.1, Fig. 4.3)", run=_run)
