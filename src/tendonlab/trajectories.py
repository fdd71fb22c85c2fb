"""Trajectories for following experiments: circles (the thesis's two ways), lines, user CSVs.

* :func:`circle_from_model` is Algorithm 7 (section 5.4): the model's tips on a grid of canonical
  actions (0.5 mm steps, at least one cable at zero: the "six segments" of Fig. 5.5), those at a
  plane ``plane`` mm below the top of the workspace, their centre and mean radius, 100 points.
* :func:`circle_from_data` is section 5.5: measured tips near a plane at ``height`` along the robot
  axis, the four extreme points along the two other axes, their centre and mean radius, 100 points.
* :func:`line` and :func:`load_trajectory` (CSV ``x,y,z`` mm) for everything else.

Every target can be judged against the reachable workspace of the robot at hand with a
:class:`ReachableSurface`: the distance of a target to the nearest reachable point is the part of
any following error that no controller can remove (its "reachability floor").

All points are ``(N, 3)`` mm, in the frame of the model or data they came from; the metadata
records that frame (``"base"`` or ``"tracker"``, :mod:`tendonlab.frames`) where it is known, and
:func:`~tendonlab.control.follow.follow` and ``predict`` refuse a trajectory in another frame than
the robot or controller.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tendonlab.atomic import atomic_path
from tendonlab.data import Dataset
from tendonlab.data.lines import text_lines
from tendonlab.data.sidecar import read_sidecar, write_sidecar
from tendonlab.data.tables import read_table
from tendonlab.frames import check_frame_name, frame_of
from tendonlab.kinematics.base import ForwardMap, KinematicModel
from tendonlab.kinematics.constant_curvature import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.reachability import ReachableSurface

#: The metadata line of trajectory files of earlier versions (read, no longer written).
_META_PREFIX = "# tendonlab-trajectory:"
AXES = "xyz"


class TrajectoryError(ValueError):
    """A trajectory that cannot be built or read (too few points at a plane, a bad CSV line).

    Examples
    --------
    >>> line([0.0, 0.0, 110.0], [10.0, 0.0, 105.0], points=1)
    Traceback (most recent call last):
    ...
    tendonlab.trajectories.TrajectoryError: a line needs at least 2 points, got 1
    """


@dataclass
class Trajectory:
    """``points`` ``(N, 3)`` mm with a description (``kind``, centre, radius, plane, frame...).

    ``floor``: optional ``(N,)`` mm, each target's distance to the reachable workspace of the
    robot it was judged against (see :meth:`with_floor`); saved as a fourth column ``floor_mm``.

    Example::

        circle = circle_from_model(ConstantCurvature())
        circle.points.shape              # (100, 3) mm
        circle.save("circle.csv")        # x,y,z mm; refuses to overwrite without overwrite=True
    """

    points: np.ndarray
    metadata: dict = field(default_factory=dict)
    floor: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.points = np.atleast_2d(np.asarray(self.points, dtype=float))
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise TrajectoryError(f"trajectory points must be (N, 3) mm, got shape {self.points.shape}")
        bad = ~np.isfinite(self.points).all(axis=1)
        if bad.any():
            row = int(np.argmax(bad))
            raise TrajectoryError(f"trajectory point {row} {self.points[row].tolist()} is not finite")
        self.metadata = {"units": "mm", **self.metadata}

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def frame(self) -> str | None:
        """The frame of :attr:`points` (``"base"`` or ``"tracker"``), None where not recorded."""
        return frame_of(self.metadata)

    def with_floor(self, surface: ReachableSurface, what: str = "") -> "Trajectory":
        """The same trajectory with each target's distance to ``surface`` (its error floor)."""
        floor = surface.distance(self.points)
        meta = {**self.metadata, "floor_mean_mm": float(floor.mean()), "floor_max_mm": float(floor.max())}
        if what:
            meta["floor_against"] = what
        return Trajectory(self.points, meta, floor)

    def save(self, path, *, overwrite: bool = False) -> Path:
        """CSV: a header ``x,y,z`` (``x,y,z,floor_mm`` with a floor), one point a line, mm; the
        metadata in the sidecar ``FILE.meta.json`` (:mod:`tendonlab.data.sidecar`), so that
        ``pandas.read_csv(FILE)`` gives exactly these columns."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise TrajectoryError(f"{path}: exists already; not overwriting (choose another path)")
        columns = {f"{a}": f"target {a}, mm" for a in AXES}
        if self.floor is not None:
            columns["floor_mm"] = "distance of the target to the reachable workspace, mm"
        rows = self.points if self.floor is None else np.column_stack([self.points, self.floor])
        with atomic_path(path) as tmp:  # the CSV in full, its sidecar with its digest, then the CSV's rename
            with open(tmp, "w", newline="") as f:
                f.write("x,y,z\n" if self.floor is None else "x,y,z,floor_mm\n")
                for p in rows:
                    f.write(",".join(repr(float(v)) for v in p) + "\n")
            write_sidecar(path, self.metadata, columns, data=tmp, rows=len(rows))
        return path


def load_trajectory(path) -> Trajectory:
    """Read a trajectory CSV (``x,y,z`` mm, header optional, ``#`` comments, metadata from the
    sidecar ``FILE.meta.json`` or, in files of earlier versions, a ``# tendonlab-trajectory:``
    first line); bad lines name the line.

    NaN targets are kept (they are refused, naming the row, by whoever must reach them) only if
    written as ``nan``; a wrong column count, a word, bytes that are not UTF-8 or a last line
    without its newline (a file cut short) are refused here as
    :class:`~tendonlab.errors.DatasetError`, naming the file and line.

    Example::

        circle = load_trajectory("circle.csv")
        circle.points                    # (N, 3) mm
    """
    path = Path(path)
    metadata: dict = {}
    header = ""
    if path.exists():
        lines = text_lines(path)
        side = read_sidecar(path)
        if side is not None:
            metadata = dict(side)
        elif lines and lines[0][1].startswith(_META_PREFIX):
            try:
                metadata = json.loads(lines[0][1][len(_META_PREFIX):])
            except json.JSONDecodeError as exc:
                raise TrajectoryError(f"{path}: line 1: metadata is not valid JSON ({exc})") from exc
            if not isinstance(metadata, dict):
                raise TrajectoryError(f"{path}: line 1: metadata must be a JSON object, got {type(metadata).__name__}")
        header = next((line.strip() for _, line in lines if line.strip() and not line.startswith("#")), "")
    has_floor = header.replace(" ", "") == "x,y,z,floor_mm"
    if has_floor:
        table = read_table(path, ["x", "y", "z", "floor_mm"], allow_nan=True)
        points, floor = table[:, :3], table[:, 3].copy()
    else:
        points, floor = read_table(path, ["x", "y", "z"], allow_nan=True), None
    if len(points) == 0:
        raise TrajectoryError(f"{path}: no points")
    metadata.setdefault("source", str(path))
    if "frame" in metadata:
        check_frame_name(metadata["frame"], f"{path}: metadata frame")
    traj = Trajectory.__new__(Trajectory)  # keep NaN rows: the consumer names them
    traj.points = points
    traj.metadata = {"units": "mm", **metadata}
    traj.floor = floor
    return traj


# ------------------------------------------------------------------------------------ shapes
def circle_points(centre, radius: float, normal, points: int = 100, *, start=None) -> np.ndarray:
    """``points`` points on the circle (centre ``(3,)`` mm, ``radius`` mm, plane normal ``(3,)``).

    The first point is along ``start`` (projected into the plane; default: the first coordinate
    axis not parallel to the normal); the circle runs counter-clockwise about ``normal`` and does
    not repeat its first point.

    Examples
    --------
    >>> (circle_points([0.0, 0.0, 100.0], 10.0, [0.0, 0.0, 1.0], points=4).round(3) + 0.0).tolist()
    [[10.0, 0.0, 100.0], [0.0, 10.0, 100.0], [-10.0, 0.0, 100.0], [0.0, -10.0, 100.0]]
    """
    if points < 3:
        raise TrajectoryError(f"a circle needs at least 3 points, got {points}")
    if not (np.isfinite(radius) and radius > 0):
        raise TrajectoryError(f"circle radius must be a positive number of mm, got {radius}")
    c = np.asarray(centre, dtype=float)
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    if start is None:
        start = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = np.asarray(start, dtype=float) - n * np.dot(start, n)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    t = 2 * np.pi * np.arange(points) / points
    return c + radius * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)


def line(start, end, points: int = 100, *, frame: str | None = None) -> Trajectory:
    """``points`` evenly spaced points from ``start`` to ``end`` (both included), mm, in
    ``frame`` (``"base"``/``"tracker"``; None: not recorded).

    Examples
    --------
    >>> path = line([0.0, 0.0, 110.0], [10.0, 0.0, 105.0], points=3, frame="base")
    >>> path.points.tolist(), path.metadata["frame"]
    ([[0.0, 0.0, 110.0], [5.0, 0.0, 107.5], [10.0, 0.0, 105.0]], 'base')
    """
    if points < 2:
        raise TrajectoryError(f"a line needs at least 2 points, got {points}")
    a, b = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    f = np.linspace(0.0, 1.0, points)[:, None]
    meta = {"kind": "line", "start": a.tolist(), "end": b.tolist(), "points": points}
    if frame is not None:
        meta["frame"] = check_frame_name(frame, "line frame")
    return Trajectory(a + f * (b - a), meta)


def circle_from_model(model: ForwardMap | None = None, *, plane: float = 8.0, step: float = 0.5, points: int = 100, tol: float | None = None) -> Trajectory:
    """Algorithm 7: a circle through the model's workspace ``plane`` mm below its top.

    ``model``: a forward map (default the nominal :class:`ConstantCurvature`), with its ``frame``
    (base when it has none: z along the straight robot); the metadata records its frame and a kinematic model's ``to_dict()``, else the
    map's type name (a data twin). The grid is every canonical action ``0..max`` at ``step`` (at least
    one cable at zero); the tips within ``tol`` (default ``step / 4`` mm) of the plane
    ``z = z_top - plane`` are "the saved points" (the default band doubles, up to two steps,
    until six tips lie in it: a fitted model's grid has none exactly at the plane); the circle has their centre and their mean
    distance from it as radius, in that plane. A calibrated model (tracker frame) gives the
    circle of its base-frame model carried into the tracker frame (the plane across the robot's
    own axis, not the tracker's z). Raises :class:`TrajectoryError` when fewer than 6
    grid tips lie at the plane (a plane outside the workspace).

    Example::

        circle = circle_from_model(ConstantCurvature(), plane=5.0, points=100)
    """

    model = ConstantCurvature() if model is None else model
    if hasattr(model, "to_tracker") and isinstance(getattr(model, "model", None), KinematicModel):
        return _placed_circle(model, plane=plane, step=step, points=points, tol=tol)
    widen = tol is None
    tol = step / 4 if tol is None else tol
    actions = action_grid(model.rails.n_cables, step, model.rails.max_displacement)
    tips = np.asarray(model.forward(actions))
    top = float(tips[:, 2].max())
    z = top - plane
    near = np.abs(tips[:, 2] - z) <= tol
    # The nominal model's symmetric grid puts many tips exactly at the plane; a fitted model's
    # do not, so the default band widens (up to 2 steps) until six tips lie in it.
    while widen and near.sum() < 6 and tol < 2 * step:
        tol *= 2
        near = np.abs(tips[:, 2] - z) <= tol
    if near.sum() < 6:
        raise TrajectoryError(
            f"model circle: only {int(near.sum())} grid tips within {tol:g} mm of the plane {plane:g} mm below "
            f"the top (z = {z:.3f} mm); the workspace spans z {tips[:, 2].min():.3f}..{top:.3f} mm"
        )
    saved = tips[near]
    centre = np.array([saved[:, 0].mean(), saved[:, 1].mean(), z])
    radius = float(np.hypot(saved[:, 0] - centre[0], saved[:, 1] - centre[1]).mean())
    pts = circle_points(centre, radius, [0.0, 0.0, 1.0], points)
    meta = {
        "kind": "circle",
        "source": "model (Algorithm 7)",
        "model": model.to_dict() if isinstance(model, KinematicModel) else type(model).__name__,
        "frame": frame_of(model, "base"),
        "plane_below_top_mm": plane,
        "grid_step_mm": step,
        "plane_tolerance_mm": tol,
        "saved_points": int(near.sum()),
        "centre_mm": centre.tolist(),
        "radius_mm": radius,
        "normal": [0.0, 0.0, 1.0],
        "points": points,
    }
    return Trajectory(pts, meta)


def _placed_circle(model, *, plane: float, step: float, points: int, tol: float | None) -> Trajectory:
    """Algorithm 7 for a calibrated model (its base-frame model placed in the tracker frame): the
    circle of the base model, its plane across the robot's own axis, carried into the tracker
    frame. Along the tracker's z the plane would cut a tilted workspace anywhere (the ARM-Lab
    robot hangs along y)."""
    base = circle_from_model(model.model, plane=plane, step=step, points=points, tol=tol)
    meta = dict(base.metadata)
    meta.update({
        "model": model.to_dict(),
        "frame": frame_of(model, "tracker"),
        "centre_mm": np.asarray(model.to_tracker(np.array(meta["centre_mm"]))).reshape(3).tolist(),
        "normal": (np.asarray(model.rotation) @ np.array([0.0, 0.0, 1.0])).tolist(),
    })
    return Trajectory(np.asarray(model.to_tracker(base.points)).reshape(-1, 3), meta)


def robot_axis(tips: np.ndarray) -> int:
    """The coordinate axis (0, 1, 2) along the robot: the one the measured tips span least.

    A one-segment robot bending up to ~90 degrees sweeps a bowl whose depth along its axis is
    smaller than its width across it (ARM-Lab data: y spans 52 mm, x and z over 120 mm).

    Examples
    --------
    >>> tips = np.array([[0.0, 0.0, 110.0], [30.0, 0.0, 100.0], [-15.0, 26.0, 100.0], [-15.0, -26.0, 100.0]])
    >>> robot_axis(tips)
    2
    """
    span = tips.max(axis=0) - tips.min(axis=0)
    return int(np.argmin(span))


def circle_from_data(data, *, height: float | None = None, axis: int | str | None = None, points: int = 100, tol: float = 0.5,
                radius_scale: float = 1.0) -> Trajectory:
    """Section 5.5: a circle in the measured workspace at ``height`` mm along the robot axis.

    ``data``: a :class:`~tendonlab.data.Dataset` or tips ``(N, 3)`` mm (the data's frame).
    ``axis``: the robot axis (0/1/2 or ``"x"``/``"y"``/``"z"``; default :func:`robot_axis`).
    ``height``: the plane's coordinate along that axis, mm (default: halfway between the straight
    tip and the most bent one). The four extreme tips (max and min of each other coordinate) among
    those within ``tol`` mm of the plane give the centre (their mean) and radius (their mean
    distance from it). ``radius_scale`` shrinks (or grows) that radius: 0.8 keeps the circle off the
    rim of the measured workspace.

    Example::

        from tendonlab import Dataset
        circle = circle_from_data(Dataset.load("../shared/data/armlab/measured.csv"))
    """
    dataset = data if isinstance(data, Dataset) else None
    tips = np.asarray(data.tips if dataset is not None else data, dtype=float)
    if tips.ndim != 2 or tips.shape[1] != 3 or len(tips) < 4:
        raise TrajectoryError(f"data circle: need measured tips (N >= 4, 3), got shape {tips.shape}")
    if axis is None:
        k = robot_axis(tips)
    elif isinstance(axis, str):
        if axis not in AXES:
            raise TrajectoryError(f"data circle: axis {axis!r} is not one of x, y, z")
        k = AXES.index(axis)
    else:
        k = int(axis)
    lo, hi = float(tips[:, k].min()), float(tips[:, k].max())
    if height is None:
        height = 0.5 * (lo + hi)
    near = np.abs(tips[:, k] - height) <= tol
    if near.sum() < 4:
        raise TrajectoryError(
            f"data circle: only {int(near.sum())} measured tips within {tol:g} mm of {AXES[k]} = {height:g} mm; "
            f"the data spans {AXES[k]} {lo:.3f}..{hi:.3f} mm"
        )
    ring = tips[near]
    others = [j for j in range(3) if j != k]
    extremes = np.array([ring[np.argmax(ring[:, j])] for j in others] + [ring[np.argmin(ring[:, j])] for j in others])
    centre = extremes.mean(axis=0)
    centre[k] = height
    radius = float(np.linalg.norm((extremes - centre)[:, others], axis=1).mean()) * radius_scale
    normal = np.eye(3)[k]
    pts = circle_points(centre, radius, normal, points, start=np.eye(3)[others[0]])
    meta = {
        "kind": "circle",
        "source": "measured data (section 5.5)",
        "axis": AXES[k],
        "height_mm": float(height),
        "plane_tolerance_mm": tol,
        "rows_at_plane": int(near.sum()),
        "extreme_points_mm": extremes.tolist(),
        "centre_mm": centre.tolist(),
        "radius_mm": radius,
        "radius_scale": radius_scale,
        "normal": normal.tolist(),
        "points": points,
    }
    if dataset is not None:
        meta["frame"] = dataset.frame
        meta["data_fingerprint"] = dataset.fingerprint()
    return Trajectory(pts, meta)


def onto_surface(trajectory: Trajectory, surface: ReachableSurface) -> Trajectory:
    """The trajectory moved onto the reachable surface: each target replaced by its projection.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> surface = ReachableSurface.from_model(ConstantCurvature(), step=1.0)
    >>> moved = onto_surface(line([0.0, 0.0, 112.0], [0.0, 0.0, 111.0], points=2), surface)
    >>> moved.points.round(3).tolist(), round(moved.metadata["projection_max_mm"], 3)
    ([[0.0, 0.0, 110.0], [0.0, 0.0, 110.0]], 2.0)
    """
    proj = surface.project(trajectory.points)
    moved = np.linalg.norm(proj - trajectory.points, axis=1)
    meta = {**trajectory.metadata, "projected_onto_reachable": True, "projection_mean_mm": float(moved.mean()), "projection_max_mm": float(moved.max())}
    return Trajectory(proj, meta)
