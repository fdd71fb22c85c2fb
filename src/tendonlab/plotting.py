"""Figures without pyplot's global state: each function builds a Figure and saves a PNG.

matplotlib is imported when the first figure is made, not when this module is: every command
and library module that can draw imports this module, and most runs draw nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tendonlab.atomic import atomic_open

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def new_figure(size=(6.4, 4.8)) -> Figure:
    """A matplotlib Figure of ``size`` inches (width, height), 110 dpi, constrained layout."""
    from matplotlib.figure import Figure

    return Figure(figsize=size, dpi=110, layout="constrained")


def save(fig: Figure, path) -> Path:
    """Write ``fig`` to ``path`` (PNG by its suffix) atomically, creating the folder; returns the path."""
    path = Path(path)
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format=path.suffix.lstrip(".").lower() or "png")
    return path


def scatter3d(path, clouds: list[tuple[np.ndarray, str, dict]], *, title: str, elev=20, azim=-60, unit="mm") -> Path:
    """3-D scatter of one or more ``(N, 3)`` point clouds: ``[(points, label, style), ...]``."""
    fig = new_figure((6.4, 5.6))
    ax = fig.add_subplot(projection="3d")
    for points, label, style in clouds:
        points = np.atleast_2d(points)
        kwargs = {"s": 2, "alpha": 0.6, **style}
        ax.scatter(points[:, 0], points[:, 1], points[:, 2], label=label, **kwargs)
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.set_zlabel(f"z [{unit}]")
    ax.set_title(title)
    ax.view_init(elev=elev, azim=azim)
    if len(clouds) > 1 or clouds[0][1]:
        ax.legend(loc="upper left", markerscale=4)
    return save(fig, path)
