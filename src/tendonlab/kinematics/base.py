"""What kinematic models offer: displacements in, tip positions out, batch-first.

Four interfaces, each a runtime-checkable :class:`typing.Protocol` (``isinstance`` tells whether
an object offers it):

* :class:`ForwardMap`: ``rails`` and ``forward``; anything that maps cable displacements to tips
  (every model, and a data twin, whose measured map stands where a model's is expected);
* :class:`KinematicModel`: a forward map with its Jacobian and a JSON description;
* :class:`InvertibleModel`: a kinematic model with an inverse onto its canonical surface;
* :class:`BackboneModel`: a kinematic model that also gives points along the backbone.

:class:`~tendonlab.kinematics.ConstantCurvature` and
:class:`~tendonlab.kinematics.calibration.CalibratedModel` offer all four.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from tendonlab.rails import Rails


@runtime_checkable
class ForwardMap(Protocol):
    """A map from cable displacements to tip positions on given rails.

    ``rails``: the travel limits the map is meant for.
    ``forward(d)``: ``(N, n_cables)`` mm -> ``(N, 3)`` mm (a ``(n_cables,)`` input gives ``(3,)``).

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model: ForwardMap = ConstantCurvature()
    >>> model.forward(np.zeros((2, 3))).shape
    (2, 3)
    >>> model.forward([0.0, 0.0, 0.0]).round(3).tolist()
    [0.0, 0.0, 110.0]
    """

    rails: Rails

    def forward(self, d) -> np.ndarray:
        """Tip positions ``(N, 3)`` mm of displacements ``d`` ``(N, n_cables)`` mm."""
        ...


@runtime_checkable
class KinematicModel(ForwardMap, Protocol):
    """A forward map with its Jacobian and a JSON description.

    ``jacobian(d)``: ``(N, n_cables)`` mm -> ``(N, 3, n_cables)`` mm/mm, d(tip)/d(displacements).
    ``to_dict()``: the model's type and parameters, JSON-ready (for metadata and reports).

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model: KinematicModel = ConstantCurvature()
    >>> model.jacobian(np.array([[0.0, 2.0, 4.0]])).shape
    (1, 3, 3)
    >>> model.to_dict()["type"]
    'ConstantCurvature'
    """

    def jacobian(self, d) -> np.ndarray:
        """d(tip)/d(displacements) ``(N, 3, n_cables)`` (mm/mm) at ``d`` ``(N, n_cables)`` mm."""
        ...

    def to_dict(self) -> dict:
        """The model's type and parameters as a JSON-ready dict."""
        ...


@runtime_checkable
class InvertibleModel(KinematicModel, Protocol):
    """A kinematic model that can be inverted onto its canonical surface.

    ``inverse(p, tol=, on_miss=)``: tips ``(N, 3)`` mm -> canonical displacements ``(N, n)`` mm
    (smallest at zero); a tip more than ``tol`` mm off the reachable surface raises
    :class:`WorkspaceError` (``on_miss="raise"``) or gives the nearest reachable point's
    displacements (``on_miss="project"``). ``canonical(d)``: the same bend with the smallest
    displacement at zero, ``(N, n)`` mm -> ``(N, n)`` mm.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model: InvertibleModel = ConstantCurvature()
    >>> tip = model.forward([[2.0, 5.0, 0.0]])
    >>> model.inverse(tip).round(3)
    array([[2., 5., 0.]])
    >>> model.canonical([[3.0, 6.0, 1.0]])
    array([[2., 5., 0.]])
    """

    def inverse(self, p, *, tol: float = 1e-3, on_miss: str = "raise") -> np.ndarray:
        """Canonical displacements ``(N, n_cables)`` mm whose tips are ``p`` ``(N, 3)`` mm."""
        ...

    def canonical(self, d) -> np.ndarray:
        """``(N, n_cables)`` mm: the same bend as ``d`` with the smallest displacement at zero."""
        ...


@runtime_checkable
class BackboneModel(KinematicModel, Protocol):
    """A kinematic model that gives points along the backbone, base to tip.

    ``backbone(d, points)``: ``(N, n_cables)`` mm -> ``(N, points, 3)`` mm (the first point is
    the base, the last the tip).

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model: BackboneModel = ConstantCurvature()
    >>> points = model.backbone(np.array([[0.0, 4.0, 0.0]]), points=5)
    >>> points.shape, bool(np.allclose(points[:, -1], model.forward([[0.0, 4.0, 0.0]])))
    ((1, 5, 3), True)
    """

    def backbone(self, d, points: int = 20) -> np.ndarray:
        """``points`` points ``(N, points, 3)`` mm along the backbone of ``d`` ``(N, n_cables)`` mm."""
        ...


class WorkspaceError(ValueError):
    """A tip position the model cannot reach on its rails.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> ConstantCurvature().inverse([[0.0, 0.0, 200.0]])
    Traceback (most recent call last):
    ...
    tendonlab.kinematics.base.WorkspaceError: tip position row 0 [0.0, 0.0, 200.0] is 90.000 mm off the reachable surface (tolerance 0.001 mm)
    """


def as_batch(values, width: int, what: str) -> tuple[np.ndarray, bool]:
    """``values`` as a float ``(N, width)`` batch, and whether it came as a single ``(width,)`` row.

    The one shape check of batch-first inputs (``what`` names them in the error, e.g. "targets").

    Examples
    --------
    >>> as_batch([1.0, 2.0, 3.0], 3, "targets")
    (array([[1., 2., 3.]]), True)
    >>> as_batch(np.zeros((4, 3)), 3, "targets")[0].shape
    (4, 3)
    >>> as_batch(np.zeros((4, 2)), 3, "targets")
    Traceback (most recent call last):
    ...
    ValueError: targets: expected shape (N, 3), got (4, 2)
    """
    arr = np.asarray(values, dtype=float)
    single = arr.ndim == 1
    arr = np.atleast_2d(arr)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{what}: expected shape (N, {width}), got {np.shape(values)}")
    return arr, single
