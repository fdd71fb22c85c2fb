"""The figures of Experiment 1 (thesis Figs 6.1-6.4): homing as a scatter with the error
distribution, and the shapes at home.

Both take the results of :mod:`tendonlab.experiments.repeatability`; points are in the frame the
robot measures in (the base frame of a simulated robot), drawn as equal-aspect projections.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tendonlab.plotting import COLOURS, new_figure, save, styled

if TYPE_CHECKING:
    from tendonlab.experiments.repeatability import HomingResult, ShapeResult

#: Colour of each simulated structure in the figures.
STRUCTURE_COLOURS = {"structure1": COLOURS["blue"], "structure2": COLOURS["orange"], "structure3": COLOURS["green"]}
_SEED_COLOURS = [COLOURS[c] for c in ("blue", "orange", "green", "purple", "sky", "vermillion")]


@styled
def plot_homing(results: list[HomingResult], path, *, title: str, labels: list[str] | None = None, frame: str = "") -> Path:
    """Figs 6.1-6.3 for one or more runs (e.g. one per seed), pooled: each home's offset from its
    run's first home in two equal-aspect projections (top, side), the error of every move as a
    scatter (no lines: the trials are independent) and the error histogram. The annotated mean
    is over every move of every run, i.e. the mean of the runs' means (equal moves), which is
    what the report's row shows. ``labels``: one per run (default ``run 1..``); ``frame``: the
    measurements' frame, named in the panel titles. Saves a PNG at ``path``.

    Examples
    --------
    >>> from tendonlab.experiments.repeatability import homing_test
    >>> from tendonlab.robots import make_robot
    >>> homing = homing_test(make_robot("sim:structure1", seed=0), moves=5, seed=0)
    >>> plot_homing([homing], "homing.png", title="Homing of sim:structure1 (5 moves, seed 0)").name
    'homing.png'
    """
    labels = labels or [f"run {k + 1}" for k in range(len(results))]
    if len(labels) != len(results):
        raise ValueError(f"plot_homing: {len(results)} runs but {len(labels)} labels")
    errors = np.concatenate([r.errors for r in results])
    mean = float(np.mean([r.errors.mean() for r in results]))
    fig = new_figure((9.0, 7.2))
    grid = fig.add_gridspec(2, 3, width_ratios=(1.0, 1.0, 0.45))
    top, side = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
    scatter = fig.add_subplot(grid[1, :2])
    hist = fig.add_subplot(grid[1, 2], sharey=scatter)
    for k, (res, label) in enumerate(zip(results, labels)):
        colour = _SEED_COLOURS[k % len(_SEED_COLOURS)]
        d = res.homes - res.first
        top.scatter(d[:, 0], d[:, 1], s=9, color=colour, alpha=0.7, label=label if len(results) > 1 else None)
        side.scatter(d[:, 0], d[:, 2], s=9, color=colour, alpha=0.7)
        scatter.scatter(np.arange(1, len(res.errors) + 1), res.errors, s=9, color=colour, alpha=0.7)
    where = f", {frame}" if frame else ""
    for ax, (i, j), view in ((top, (0, 1), "top view (along z)"), (side, (0, 2), "side view (along y)")):
        ax.scatter([0.0], [0.0], s=60, marker="x", color="black", label="first home" if ax is top else None, zorder=3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{'xyz'[i]} - first home [mm]")
        ax.set_ylabel(f"{'xyz'[j]} - first home [mm]")
        ax.set_title(f"home points, {view}{where}")
    for ax in (scatter, hist):
        line = ax.axhline(mean, color=COLOURS["vermillion"], lw=1.2)
    key = fig.add_subplot(grid[0, 2])  # the legend, beside the views (it would cover points)
    key.set_axis_off()
    handles, names = top.get_legend_handles_labels()
    key.legend([*handles, line], [*names, f"mean error {mean:.3f} mm"], loc="center left")
    scatter.set_xlabel("move")
    scatter.set_ylabel("distance to the first home [mm]")
    scatter.set_title(f"homing error of each move ({len(errors)} moves)")
    scatter.set_ylim(bottom=0.0)
    hist.hist(errors, bins=min(30, max(5, len(errors) // 8)), orientation="horizontal", color=COLOURS["sky"])
    hist.set_xlabel("moves")
    hist.set_title("distribution")
    hist.tick_params(labelleft=False)
    fig.suptitle(title)
    return save(fig, path)


@styled
def plot_shapes(results: dict[str, ShapeResult], path, *, title: str = "Shapes in the home position") -> Path:
    """Fig. 6.4: per motion, each structure's markers after homing: distance from the straight
    line against position along it (the black line is the straight ground truth), each legend
    entry with the motion's mean distance (the Table 6.1 value of that run); a PNG at ``path``.

    Examples
    --------
    >>> from tendonlab.experiments.repeatability import shape_test
    >>> from tendonlab.robots import make_robot
    >>> shape = shape_test(make_robot("sim:structure1", seed=0))
    >>> plot_shapes({"structure1": shape}, "shapes.png").name
    'shapes.png'
    """
    fig = new_figure((9.0, 6.4))
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    motions = next(iter(results.values())).shapes if results else {}
    for ax, motion in zip(axes.ravel(), motions):
        ax.axhline(0.0, color="black", lw=1.5)
        for k, (name, res) in enumerate(results.items()):
            centroid, direction = res.line
            start = np.nanmin((res.reference - centroid) @ direction)  # the first marker at home
            along = (res.shapes[motion] - centroid) @ direction - start
            colour = STRUCTURE_COLOURS.get(name, _SEED_COLOURS[k % len(_SEED_COLOURS)])
            d = res.distances(motion)
            ax.plot(along, d, "o-", color=colour, ms=4, label=f"{name}: mean {np.nanmean(d):.3f} mm")
        ax.set_title(f"after {motion}")
        ax.legend(loc="upper left")
    for ax in axes[1]:
        ax.set_xlabel("along the straight line, from the first marker [mm]")
    for ax in axes[:, 0]:
        ax.set_ylabel("distance from the line [mm]")
    fig.suptitle(title)
    return save(fig, path)
