"""Figures without pyplot's global state: each function builds a Figure and saves a PNG.

matplotlib is imported when the first figure is made, not when this module is: every command
and library module that can draw imports this module, and most runs draw nothing.

Every figure of tendonlab is drawn under one style, the package file ``tendonlab.mplstyle``
(:data:`STYLE`): a plotting function is decorated with :func:`styled`, which applies the style
while it runs and leaves matplotlib's settings as they were. Points are drawn as 2-D projections
with equal aspect (:func:`views`, :func:`project`) in a named frame, colour that means a value
gets a colourbar, and :data:`COLOURS` holds the colour-blind-safe palette (Okabe and Ito).
"""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from tendonlab.atomic import atomic_open

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: The matplotlib style file of every tendonlab figure (package data).
STYLE = Path(__file__).with_name("tendonlab.mplstyle")
#: Colour-blind-safe colours (Okabe and Ito); the style's colour cycle is in this order.
COLOURS = {
    "blue": "#0072B2", "orange": "#E69F00", "green": "#009E73", "purple": "#CC79A7",
    "sky": "#56B4E9", "vermillion": "#D55E00", "yellow": "#F0E442", "black": "#000000",
}
#: The coordinate planes :func:`project` draws: name -> (horizontal axis, vertical axis).
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2), "yx": (1, 0), "zx": (2, 0), "zy": (2, 1)}
_PLANE_TITLES = {"xy": "top view (along z)", "yx": "top view (along z)", "xz": "side view (along y)",
                 "zx": "side view (along y)", "yz": "side view (along x)", "zy": "side view (along x)"}


def styled(function: Callable) -> Callable:
    """Decorator: run a plotting ``function`` under :data:`STYLE` (matplotlib's settings are
    restored afterwards; matplotlib is imported on the first call).

    Example::

        @styled
        def plot_errors(errors, path):
            fig = new_figure((6.4, 3.6))
            fig.add_subplot().plot(errors, ".")
            return save(fig, path)
    """

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        import matplotlib.style

        with matplotlib.style.context(STYLE):
            return function(*args, **kwargs)

    return wrapper


def new_figure(size=(6.4, 4.8), dpi: int = 110) -> Figure:
    """A matplotlib Figure of ``size`` inches (width, height) at ``dpi``, constrained layout.

    Examples
    --------
    >>> fig = new_figure((4, 3), dpi=50)
    >>> fig.get_size_inches().tolist(), fig.dpi
    ([4.0, 3.0], 50)
    """
    from matplotlib.figure import Figure

    return Figure(figsize=size, dpi=dpi, layout="constrained")


def figure_rgb(fig: Figure) -> np.ndarray:
    """The figure drawn to pixels: ``(H, W, 3)`` uint8 RGB (``H, W`` = inches x dpi).

    Examples
    --------
    >>> rgb = figure_rgb(new_figure((4, 3), dpi=50))
    >>> rgb.shape, rgb.dtype
    ((150, 200, 3), dtype('uint8'))
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class ReachPicture:
    """A reach drawn to pixels, side view (x-z) and top view (x-y), mm: the backbone, the tip and
    the target. The figure and its artists are made once and updated per picture (tens of ms).

    Example::

        picture = ReachPicture()
        rgb = picture.draw(None, tip=[0, 0, 110], target=[5, 0, 109])   # (256, 512, 3) uint8
    """

    VIEWS = ((0, 2), (0, 1))

    def __init__(self, size=(6.4, 3.2), dpi: int = 80) -> None:
        from matplotlib.figure import Figure

        self.figure = Figure(figsize=size, dpi=dpi)
        self.figure.subplots_adjust(left=0.1, right=0.98, bottom=0.16, top=0.9, wspace=0.35)
        self.axes = self.figure.subplots(1, 2)
        self._lines = []
        for ax, names in zip(self.axes, (("x", "z"), ("x", "y"))):
            backbone = ax.plot([], [], "-", color="0.35", lw=3, label="backbone")[0]
            target = ax.plot([], [], "x", color="tab:red", ms=9, mew=2, label="target")[0]
            tip = ax.plot([], [], "o", color="tab:blue", ms=6, label="tip")[0]
            self._lines.append((backbone, target, tip))
            ax.set_xlabel(f"{names[0]} (mm)")
            ax.set_ylabel(f"{names[1]} (mm)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, lw=0.3)
        self.axes[-1].legend(loc="upper right", fontsize=7)

    def draw(self, backbone: np.ndarray | None, tip, target, *, title: str = "") -> np.ndarray:
        """``(H, W, 3)`` uint8 of ``backbone`` ``(k, 3)`` mm base to tip (or None), ``tip`` and
        ``target`` ``(3,)`` mm."""
        tip = np.asarray(tip, dtype=float)
        target = np.asarray(target, dtype=float)
        for ax, (i, j), (line_b, line_g, line_t) in zip(self.axes, self.VIEWS, self._lines):
            if backbone is None:
                line_b.set_data([], [])
            else:
                line_b.set_data(backbone[:, i], backbone[:, j])
            line_g.set_data([target[i]], [target[j]])
            line_t.set_data([tip[i]], [tip[j]])
            ax.relim()
            ax.autoscale_view()
        self.axes[0].set_title(title, fontsize=9)
        return figure_rgb(self.figure)


def save(fig: Figure, path) -> Path:
    """Write ``fig`` to ``path`` (PNG by its suffix) atomically, creating the folder; returns the path.

    Examples
    --------
    >>> fig = new_figure((4, 3), dpi=50)
    >>> _ = fig.subplots().plot([0, 1], [0, 1])
    >>> save(fig, "figures/line.png").name
    'line.png'
    """
    path = Path(path)
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format=path.suffix.lstrip(".").lower() or "png", dpi=110)
    return path


def short_label(text: str) -> str:
    """``text`` (e.g. a robot SPEC) with every file path shortened to its file name, for figure
    titles (a full path gets clipped).

    Example::

        short_label("twin:/data/armlab/measured.csv?noise=0.1")  # 'twin:measured.csv?noise=0.1'
    """
    parts = re.split(r"([\s:?&=]+)", str(text))
    return "".join(p if p.startswith("//") or not re.search(r"[/\\]", p) else re.split(r"[/\\]", p.rstrip("/\\"))[-1] for p in parts)


def project(ax: Axes, clouds: list[tuple[np.ndarray, str, dict]], plane: str = "xy", *, unit: str = "mm", frame: str = ""):
    """Draw point clouds ``[(points (N, 3), label, scatter style), ...]`` on ``ax`` projected on
    a coordinate ``plane`` (a key of :data:`PLANES`), with equal aspect; the axes are labelled
    ``x [mm]`` etc. and the title names the view and ``frame``. Returns the last scatter (for a
    colourbar).

    Example::

        project(fig.add_subplot(), [(tips, "tips", {"c": tips[:, 2]})], "xy", frame="base frame")
    """
    if plane not in PLANES:
        raise ValueError(f"plane {plane!r} is not one of {list(PLANES)}")
    i, j = PLANES[plane]
    names = "xyz"
    last = None
    for points, label, style in clouds:
        p = np.atleast_2d(np.asarray(points, dtype=float))
        last = ax.scatter(p[:, i], p[:, j], **{"s": 2, "label": label or None, **style})
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{names[i]} [{unit}]")
    ax.set_ylabel(f"{names[j]} [{unit}]")
    ax.set_title(f"{_PLANE_TITLES[plane]}{', ' + frame if frame else ''}")
    return last


@styled
def views(
    path, clouds: list[tuple[np.ndarray, str, dict]], *, title: str, planes=("xy", "xz"), frame: str = "",
    colourbar: str | None = None, unit: str = "mm", size=None,
) -> Path:
    """A figure of equal-aspect projections, one panel per plane, saved as a PNG at ``path``.

    ``clouds``: ``[(points (N, 3) mm, label, scatter style), ...]``. A cloud whose style has an
    array ``c`` is coloured by that value on one scale shared by all panels, and ``colourbar``
    names it (e.g. ``"z [mm]"``); a value without a name is refused. ``frame`` names the frame
    of the points in each panel's title; ``title`` is the figure's title (no file paths: they
    get clipped).

    Example::

        views("workspace.png", [(tips, "", {"c": tips[:, 2]})], title="Workspace", colourbar="z [mm]",
              frame="base frame")
    """
    valued = [np.asarray(style["c"], dtype=float) for _, _, style in clouds if np.ndim(style.get("c")) == 1]
    if valued and not colourbar:
        raise ValueError("views: a cloud is coloured by a value (style 'c'); name it with colourbar=")
    if valued:
        lo = min(float(np.nanmin(v)) for v in valued)
        hi = max(float(np.nanmax(v)) for v in valued)
        clouds = [(p, label, {"vmin": lo, "vmax": hi, **style} if np.ndim(style.get("c")) == 1 else style) for p, label, style in clouds]
    fig = new_figure(size or (4.2 * len(planes) + (0.8 if valued else 0.0), 4.4))
    axes = fig.subplots(1, len(planes), squeeze=False)[0]
    mappable = None
    for ax, plane in zip(axes, planes):
        last = project(ax, clouds, plane, unit=unit, frame=frame)
        mappable = last if valued else mappable
    if valued:
        fig.colorbar(mappable, ax=list(axes), shrink=0.85, label=colourbar)
    labelled = [label for _, label, _ in clouds if label]
    if labelled:
        legend = fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=len(labelled))
        for handle in legend.legend_handles:
            handle.set_sizes([25.0])
    fig.suptitle(title)
    return save(fig, path)


def plane_axes(points: np.ndarray, *, snap_deg: float = 10.0) -> tuple[np.ndarray, np.ndarray, tuple[str, str, str]]:
    """The plane of ``points`` ``(N, 3)`` (e.g. a circular trajectory) for a planar view:
    ``(origin (3,), axes (3, 3), names)`` with ``axes`` rows ``u``, ``v`` (in the plane) and ``w``
    (its normal), orthonormal and right-handed. A plane within ``snap_deg`` of a coordinate plane
    is that plane (``u``, ``v`` along the frame's axes, named ``"x"``, ``"y"``...); any other is
    the points' principal plane (named ``"u"``, ``"v"``, ``"w"``).

    Example::

        origin, axes, names = plane_axes(circle)   # a circle at constant z: names ('x', 'y', 'z')
        uv = (circle - origin) @ axes[:2].T          # (N, 2) in-plane coordinates, mm
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    origin = p.mean(axis=0)
    if len(p) < 3:
        return origin, np.eye(3), ("x", "y", "z")
    _, _, vt = np.linalg.svd(p - origin, full_matrices=True)
    normal = vt[2]
    k = int(np.argmax(np.abs(normal)))
    if abs(normal[k]) >= np.cos(np.radians(snap_deg)):
        i, j = [a for a in range(3) if a != k]
        axes = np.eye(3)[[i, j, k]]
        if np.linalg.det(axes) < 0:  # keep it right-handed: u, v, w = (y, x, -z) is not
            axes[2] = -axes[2]
        return origin, axes, ("xyz"[i], "xyz"[j], "xyz"[k])
    u, v = vt[0], vt[1]
    return origin, np.array([u, v, np.cross(u, v)]), ("u", "v", "w")


def running_mean(x: np.ndarray, y: np.ndarray, *, bins: int = 40, geometric: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Windowed mean of ``y`` ``(N,)`` over ``x`` ``(N,)`` (e.g. episode returns over training
    steps): ``bins`` windows of equal width in ``x``, each the (``geometric``) mean of the ``y``
    whose ``x`` falls in it; returns ``(centres, means)`` of the non-empty windows, in ``x``
    order. Equal ``x`` values (episodes ending at the same step) share a window, so the curve
    has one value per window, not a sawtooth.

    Example::

        t, m = running_mean(np.array([1, 2, 2, 3]), np.array([1.0, 2.0, 4.0, 3.0]), bins=2)
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"running_mean: x and y must be (N,) of one length, got {x.shape} and {y.shape}")
    if len(x) == 0:
        return x, y
    edges = np.linspace(x.min(), x.max(), bins + 1) if x.max() > x.min() else np.array([x.min(), x.min() + 1.0])
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    values = np.log(y) if geometric else y
    centres, means = [], []
    for b in np.unique(which):
        mask = which == b
        centres.append(x[mask].mean())
        means.append(values[mask].mean())
    means = np.asarray(means)
    return np.asarray(centres), (np.exp(means) if geometric else means)
