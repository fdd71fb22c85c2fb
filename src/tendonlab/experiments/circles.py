"""The circles of Experiments 3 and 4 with their reachability floor (``tendonlab trajectory circle``).

Each point of a circle gets its distance to the reachable workspace of the model or data it came
from (:meth:`~tendonlab.trajectories.Trajectory.with_floor`): the part of any following error
that no controller can remove. Points are ``(N, 3)`` mm in the frame of that model or data.
"""

from __future__ import annotations

from tendonlab.data import Dataset, DatasetError
from tendonlab.kinematics.base import ForwardMap, InvertibleModel
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.robots.twin import DataTwin
from tendonlab.trajectories import Trajectory, circle_from_data, circle_from_model, onto_surface


def dataset_surface(data: Dataset) -> ReachableSurface:
    """The reachable surface of a measured dataset: the data twin's exact one for a grid
    dataset, the plane fit of its tips ``(N, 3)`` mm otherwise.

    Examples
    --------
    A grid dataset of the nominal model (61 canonical actions, 2.5 mm apart):

    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)
    >>> data = Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base", "max_displacement": 10.0})
    >>> surface = dataset_surface(data)
    >>> type(surface).__name__
    'ReachableSurface'
    """
    try:
        return DataTwin(data).reachable_surface()
    except DatasetError:
        return ReachableSurface.from_points(data.tips)


def circle_from_model_with_floor(
    model: ForwardMap, *, plane: float = 8.0, step: float = 0.5, points: int = 100, tol: float | None = None,
    on_surface: bool = False,
) -> Trajectory:
    """:func:`~tendonlab.trajectories.circle_from_model` (Algorithm 7, base frame, mm) with each
    point's floor against the model's reachable surface; ``on_surface`` first moves every point
    onto that surface. A model without an inverse (a data twin) gives the circle without floor.

    Examples
    --------
    An 8-point circle of the nominal model, ``(8, 3)`` mm, and each point's floor ``(8,)`` mm;
    moved onto the surface first, nothing is left of the floor:

    >>> from tendonlab.kinematics import ConstantCurvature
    >>> circle = circle_from_model_with_floor(ConstantCurvature(), points=8)
    >>> circle.points.shape, circle.floor.shape, circle.metadata["floor_against"]
    ((8, 3), (8,), "the model's surface")
    >>> bool(circle_from_model_with_floor(ConstantCurvature(), points=8, on_surface=True).floor.max() < 1e-6)
    True
    """
    traj = circle_from_model(model, plane=plane, step=step, points=points, tol=tol)
    surface = ReachableSurface.from_model(model) if isinstance(model, InvertibleModel) else None
    return _with_floor(traj, surface, on_surface, "the model's surface")


def circle_from_data_with_floor(
    data: Dataset, *, height: float | None = None, axis: str | None = None, points: int = 100, tol: float = 0.5,
    radius_scale: float = 1.0, on_surface: bool = False,
) -> Trajectory:
    """:func:`~tendonlab.trajectories.circle_from_data` (section 5.5, the data's frame, mm) with
    each point's floor against :func:`dataset_surface`; ``on_surface`` first moves every point
    onto that surface.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)
    >>> data = Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base", "max_displacement": 10.0})
    >>> circle = circle_from_data_with_floor(data, points=8)
    >>> circle.points.shape, circle.floor.shape, circle.metadata["floor_against"]
    ((8, 3), (8,), "the data's surface")
    """
    traj = circle_from_data(data, height=height, axis=axis, points=points, tol=tol, radius_scale=radius_scale)
    return _with_floor(traj, dataset_surface(data), on_surface, "the data's surface")


def _with_floor(traj: Trajectory, surface: ReachableSurface | None, on_surface: bool, what: str) -> Trajectory:
    if surface is None:
        return traj
    if on_surface:
        traj = onto_surface(traj.with_floor(surface), surface)
    return traj.with_floor(surface, what=what)
