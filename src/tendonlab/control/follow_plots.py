"""The plots of a following run (Figs 6.10-6.15): the path against the targets, and the error per
point; :meth:`~tendonlab.control.follow.FollowResult.save` writes both."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tendonlab.plotting import COLOURS, new_figure, plane_axes, save, short_label, styled

if TYPE_CHECKING:
    from tendonlab.control.follow import FollowResult

__all__ = ["plot_errors", "plot_path"]


@styled
def plot_path(result: FollowResult, path, title: str | None = None, *, frame: str = "") -> Path:
    """The measured tips against the target trajectory (Figs 6.10, 6.12, 6.14) as a planar view:
    the trajectory's plane (:func:`~tendonlab.plotting.plane_axes`; a coordinate plane of the
    robot's frame when the trajectory lies in one) with equal aspect, and each point's offset
    from that plane. ``frame`` names the frame of the points. Saves a PNG at ``path``.

    Examples
    --------
    >>> from tendonlab import follow, make_controller
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model = ConstantCurvature()
    >>> targets = model.forward(np.array([[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]]))   # (3, 3) mm
    >>> plot_path(follow(make_controller("cc"), model, targets), "path.png", frame="base frame")
    PosixPath('path.png')
    """
    origin, axes, names = plane_axes(result.targets)
    uvw = {key: (points - origin) @ axes.T for key, points in (("t", result.targets), ("m", result.tips))}
    fig = new_figure((10.0, 4.6))
    grid = fig.add_gridspec(1, 2, width_ratios=(1.0, 1.1))
    ax, off = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    t, m = uvw["t"], uvw["m"]
    ax.plot(*np.vstack([t, t[:1]])[:, :2].T, "-", color=COLOURS["blue"], lw=1.2, label="target")
    r = None
    if result.projections is not None and result.floor.max() > 1e-6:
        r = (result.projections - origin) @ axes.T
        ax.plot(*r[:, :2].T, ".", color=COLOURS["green"], ms=3, label="reachable target")
    ax.plot(*m[:, :2].T, "o", color=COLOURS["orange"], ms=3, label="measured tip")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{names[0]} [mm]")
    ax.set_ylabel(f"{names[1]} [mm]")
    ax.set_title(f"in the trajectory's plane{', ' + frame if frame else ''}")
    k = np.arange(1, len(t) + 1)
    off.plot(k, t[:, 2], "-", color=COLOURS["blue"], lw=1.2, label="target")
    if r is not None:
        off.plot(k, r[:, 2], ".", color=COLOURS["green"], ms=3, label="reachable target")
    off.plot(k, m[:, 2], "o", color=COLOURS["orange"], ms=3, label="measured tip")
    off.set_xlabel("trajectory point")
    off.set_ylabel(f"offset from the plane, along {names[2]} [mm]")
    off.set_title("out of the plane")
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=3)
    fig.suptitle(short_label(title or f"{result.controller} on {result.robot}"))
    return save(fig, path)


@styled
def plot_errors(result: FollowResult, path, title: str | None = None) -> Path:
    """Error per trajectory point, with mean/max/min (Figs 6.11, 6.13, 6.15, three decimals as
    the report prints them), and the reachability floor; a PNG at ``path``.

    Examples
    --------
    >>> from tendonlab import follow, make_controller
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model = ConstantCurvature()
    >>> targets = model.forward(np.array([[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]]))   # (3, 3) mm
    >>> plot_errors(follow(make_controller("cc"), model, targets), "errors.png").exists()
    True
    """
    fig = new_figure((6.8, 4.4))
    ax = fig.add_subplot()
    e = result.measured_errors
    k = np.arange(1, len(e) + 1)
    ax.plot(k, e, "-o", ms=2.5, lw=1, color=COLOURS["blue"],
            label=f"measured error (mean {e.mean():.3f}, max {e.max():.3f}, min {e.min():.3f} mm)")
    true = result.true_errors
    if true is not None and np.abs(true - e).max() > 1e-9:
        ax.plot(k, true, "-x", ms=2.5, lw=1, color=COLOURS["purple"],
                label=f"true error, noise-free tip (mean {true.mean():.3f} mm)")
    if result.projections is not None:
        to_reachable = result.measured_errors_to_reachable
        ax.plot(k, to_reachable, "-", lw=1, color=COLOURS["orange"],
                label=f"measured error to reachable target (mean {to_reachable.mean():.3f} mm)")
        ax.plot(k, result.floor, ":", lw=1.2, color="0.35", label=f"reachability floor (mean {result.floor.mean():.3f} mm)")
    ax.axhline(e.mean(), color=COLOURS["blue"], lw=0.6, ls="--")
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("trajectory point")
    ax.set_ylabel("error [mm]")
    ax.set_title(short_label(title or f"Following error, {result.controller} on {result.robot}"))
    fig.legend(loc="outside lower center")
    return save(fig, path)
