"""The reachable set of a robot: distances of targets to it and nearest reachable points.

The distance of a target to the nearest reachable point is the part of any following error that
no controller can remove (its "reachability floor"). All points are ``(N, 3)`` mm in the frame of
the model or data the surface was built from.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tendonlab.errors import TargetError
from tendonlab.kinematics.base import InvertibleModel
from tendonlab.kinematics.canonical import canonical_step_rule, to_canonical
from tendonlab.kinematics.grid import action_grid, coarse_step
from tendonlab.kinematics.solver import box_step, solve
from tendonlab.rails import Rails

__all__ = ["DEFAULT_MAX_DISTANCE_MM", "FLOOR_SHIFTS_MM", "ReachableSurface", "check_targets", "reach_floor", "refuse_far"]

#: Targets farther than this from the reachable workspace are refused by default (mm).
DEFAULT_MAX_DISTANCE_MM = 10.0

#: Shifts (mm, every cable) of the canonical inverse that start :func:`reach_floor`'s search.
FLOOR_SHIFTS_MM = (0.0, 0.3, 1.0)
#: The most grid actions :meth:`ReachableSurface.from_model` samples by default.
MAX_SURFACE_SAMPLES = 40_000


class ReachableSurface:
    """The reachable set of a robot, for distances and nearest reachable points.

    Built from a dense sample of reachable tips ``tips`` ``(M, 3)`` mm (the measured data, or a
    fine sampling of a twin or model), in one of two kinds:

    * a point sample (:meth:`from_points`): the nearest reachable point is the projection onto
      the plane fitted through the ``k`` nearest samples, which averages the measurement noise
      of the samples and removes the grid's gaps; a target beyond the sampled patch (outside the
      workspace) falls back to its nearest sample;
    * a forward map (:meth:`from_model`, :meth:`from_forward`): ``forward`` with the commands
      ``actions`` ``(M, n)`` mm of the samples and the ``rails``; the nearest point is searched by
      canonical Gauss-Newton on ``forward`` from the ``k`` nearest samples (and from
      ``model_inverse(p, on_miss="project")``, a model's own projection, if given), with the
      analytic ``jacobian`` if given, else finite differences.

    Example::

        surface = ReachableSurface.from_model(ConstantCurvature(), step=1.0)
        surface.distance([[0.0, 0.0, 120.0]])           # (1,) mm from the reachable set
        surface.project([[0.0, 0.0, 120.0]])            # (1, 3) nearest reachable point, mm
    """

    def __init__(
        self,
        *,
        tips: np.ndarray,
        k: int = 12,
        forward: Callable[[np.ndarray], np.ndarray] | None = None,
        actions: np.ndarray | None = None,
        rails: Rails | None = None,
        jacobian: Callable[[np.ndarray], np.ndarray] | None = None,
        model_inverse: Callable[..., np.ndarray] | None = None,
    ) -> None:
        from scipy.spatial import cKDTree

        self.k = k
        self.tips = np.asarray(tips, dtype=float)
        if self.tips.ndim != 2 or self.tips.shape[1] != 3 or len(self.tips) < k:
            raise ValueError(f"ReachableSurface: tips must be (M >= {k}, 3) mm, got {self.tips.shape}")
        self.forward = forward
        self.actions = None if actions is None else np.asarray(actions, dtype=float)
        self.rails = rails
        self.jacobian = jacobian
        self.model_inverse = model_inverse
        if forward is None and any(v is not None for v in (actions, rails, jacobian, model_inverse)):
            raise ValueError("ReachableSurface: actions=, rails=, jacobian= and model_inverse= need forward=")
        if forward is not None:
            if self.actions is None or rails is None:
                raise ValueError("ReachableSurface: a forward-map surface needs the actions= of its tips and the rails=")
            if self.actions.shape != (len(self.tips), rails.n_cables):
                raise ValueError(
                    f"ReachableSurface: actions must be ({len(self.tips)}, {rails.n_cables}) mm, one per tip, "
                    f"got {self.actions.shape}"
                )
        self._tree = cKDTree(self.tips)

    @classmethod
    def from_model(cls, model: InvertibleModel, *, step: float | None = None, starts: int = 4) -> "ReachableSurface":
        """The exact canonical surface (more than three cables: volume) of an invertible model.

        ``step``: mm of the canonical grid whose tips start the search; default 0.5 mm, coarser
        where that grid would have more than :data:`MAX_SURFACE_SAMPLES` actions (more cables).

        The nearest point is polished by Gauss-Newton on the model, with its analytic Jacobian
        (until the residual is normal to the surface), from the model's own projection
        (``inverse(p, on_miss="project")``) and from the ``starts`` nearest tips of the canonical
        grid at ``step`` mm, keeping the best: the analytic projection alone can stop short near
        the straight pose. A model without an inverse: sample its tips on the grid and use
        :meth:`from_points`.
        """
        if not isinstance(model, InvertibleModel):
            raise TypeError(
                "ReachableSurface.from_model: needs an invertible model (rails, forward, jacobian, to_dict, "
                f"inverse, canonical), got {type(model).__name__}"
            )
        n, limit = model.rails.n_cables, model.rails.max_displacement
        if step is None:
            step = max(0.5, coarse_step(n, limit, MAX_SURFACE_SAMPLES))
        grid = action_grid(n, step, limit)
        return cls(
            tips=np.asarray(model.forward(grid)),
            k=starts,
            forward=model.forward,
            actions=grid,
            rails=model.rails,
            jacobian=model.jacobian,
            model_inverse=model.inverse,
        )

    @classmethod
    def of_map(cls, model, *, step: float = 0.1) -> "ReachableSurface":
        """The reachable set of a noise-free map ``model`` (``rails``, ``forward`` ``(N, n)`` mm ->
        ``(N, 3)`` mm): its exact canonical surface (:meth:`from_model`) if it can be inverted,
        else its tips on the canonical grid at ``step`` mm (:meth:`from_points`).

        Example: ``ReachableSurface.of_map(ConstantCurvature()).distance([[0, 0, 105]])``.
        """
        if isinstance(model, InvertibleModel):
            return cls.from_model(model)
        grid = action_grid(model.rails.n_cables, step, model.rails.max_displacement)
        return cls.from_points(np.asarray(model.forward(grid)))

    @classmethod
    def from_points(cls, tips, k: int = 12) -> "ReachableSurface":
        """A point-sampled surface: reachable tips ``(M, 3)`` mm, planes fitted through ``k`` neighbours."""
        return cls(tips=tips, k=k)

    @classmethod
    def from_forward(cls, forward, actions, tips, rails: Rails, *, starts: int = 16) -> "ReachableSurface":
        """The exact reachable set of a noise-free ``forward`` map (a data twin's ``predict``).

        ``actions`` ``(M, n)`` mm / ``tips`` ``(M, 3)`` mm: samples of it (the measured grid) to
        start from; the nearest point is refined by Gauss-Newton on ``forward`` (finite
        differences) from the ``starts`` nearest samples, keeping the best: a measured surface
        can have steps (drift during collection), so the nearest reachable point is searched,
        not assumed from a smooth fit.
        """
        return cls(tips=tips, k=starts, forward=forward, actions=actions, rails=rails)

    def project(self, points) -> np.ndarray:
        """Nearest reachable points ``(N, 3)`` mm for ``points`` ``(N, 3)`` mm."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if not np.isfinite(pts).all():
            row = int(np.argmax(~np.isfinite(pts).all(axis=1)))
            raise TargetError(f"point {row} {pts[row].tolist()} is not finite")
        if self.forward is not None:
            return self._project_forward(pts)
        dist, idx = self._tree.query(pts, k=self.k)
        nb = self.tips[idx]  # (N, k, 3)
        c = nb.mean(axis=1)
        centred = nb - c[:, None, :]
        # The normal is the direction of least spread of the neighbours (smallest singular vector).
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        normal = vt[:, 2, :]
        proj = pts - normal * np.einsum("ij,ij->i", pts - c, normal)[:, None]
        # Beyond the patch of neighbours, the plane says nothing: use the nearest sample.
        outside = np.linalg.norm(proj - c, axis=1) > dist[:, -1]
        proj[outside] = nb[outside, 0]
        return proj

    def nearest_actions(self, points) -> np.ndarray:
        """Canonical commands ``(N, n)`` mm of the nearest reachable points (forward-map surfaces)."""
        if self.forward is None:
            raise ValueError("nearest_actions: this surface is a point sample without commands")
        return self._project_forward(np.atleast_2d(np.asarray(points, dtype=float)), actions=True)

    def _project_forward(self, pts: np.ndarray, iterations: int = 8, h: float = 0.02, actions: bool = False) -> np.ndarray:
        """Nearest reachable tips ``(N, 3)`` mm (``actions``: their commands ``(N, n)`` mm) of
        ``pts`` ``(N, 3)`` mm: canonical Gauss-Newton on the forward map from the nearest samples
        (and the model's own projection), analytic Jacobian if given, else one-sided differences
        of ``h`` mm that stay on the rails; each step backtracked until the tip gets closer."""
        _, idx = self._tree.query(pts, k=self.k)
        starts = self.actions[np.atleast_2d(idx.reshape(len(pts), -1))]  # (N, starts, n)
        if self.model_inverse is not None:
            starts = np.concatenate([starts, np.asarray(self.model_inverse(pts, on_miss="project"))[:, None, :]], axis=1)
        analytic = self.jacobian is not None
        result = solve(
            lambda d, rows: self.forward(d) - pts[rows],
            starts,
            jacobian=(lambda d, rows: self.jacobian(d)) if analytic else None,
            project=to_canonical,
            step=canonical_step_rule(self.rails, damping=1e-9 if analytic else 1e-3),
            max_iterations=iterations,
            tries=6,
            fd_step=h,
            upper=self.rails.max_displacement,
        )
        return result.solution if actions else np.asarray(self.forward(result.solution))

    def distance(self, points) -> np.ndarray:
        """``(N,)`` mm: distance of each point to the reachable workspace (its error floor)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return np.linalg.norm(self.project(pts) - pts, axis=1)


def reach_floor(model: InvertibleModel, targets, *, canonical: bool = False) -> np.ndarray:
    """Distance ``(N,)`` mm of each target ``(N, 3)`` mm to the nearest tip the model reaches on its rails.

    ``canonical=False``: any command in the rail cube (compression included), found by
    box-bounded Gauss-Newton on the model's Jacobian from three starts, the canonical inverse
    plus :data:`FLOOR_SHIFTS_MM` on every cable (clipped to the rails); ``canonical=True``: the
    canonical surface only (smallest pull zero). No controller on the model gets closer.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> reach_floor(ConstantCurvature(), [[0.0, 0.0, 110.0], [0.0, 0.0, 120.0]]).round(3)
    array([ 0., 10.])
    """
    pts = np.atleast_2d(np.asarray(targets, dtype=float))
    start = np.asarray(model.inverse(pts, on_miss="project"))
    if canonical:
        return np.linalg.norm(np.asarray(model.forward(start)) - pts, axis=1)
    limit = model.rails.max_displacement
    result = solve(
        lambda d, rows: np.asarray(model.forward(d)) - pts[rows],
        start[:, None, :] + np.asarray(FLOOR_SHIFTS_MM)[None, :, None],
        jacobian=lambda d, rows: np.asarray(model.jacobian(d)),
        project=lambda d: np.clip(d, 0.0, limit),
        step=box_step(0.0, limit),
        max_iterations=100,
        tolerance=1e-12,
        tries=30,
        upper=limit,
    )
    return result.error


#: A target coordinate beyond this (mm, 100 m) is refused before any projection: no continuum
#: robot reaches it, and its square overflows the distance computations.
MAX_TARGET_MM = 1e5


def check_targets(points, surface: ReachableSurface | None = None, *, max_distance: float | None = None, what: str = "target") -> np.ndarray:
    """``points`` as checked targets ``(N, 3)`` mm, the one check of a target's numbers: a
    non-finite target or a wrong shape is a :class:`~tendonlab.errors.TargetError`; with ``surface``
    and ``max_distance``, targets farther than that from it (:func:`refuse_far`).

    The error names the row (0-based), the point, and for a far target its distance and the limit.

    Examples
    --------
    >>> check_targets([[0.0, 0.0, 105.0]])
    array([[  0.,   0., 105.]])
    >>> check_targets([[0.0, 0.0, 105.0], [np.nan, 0.0, 1.0]])
    Traceback (most recent call last):
    ...
    tendonlab.errors.TargetError: target row 1: [nan, 0.0, 1.0] is not a finite point
    >>> check_targets([[1e300, 0.0, 100.0]])
    Traceback (most recent call last):
    ...
    tendonlab.errors.TargetError: target row 0: [1e+300, 0.0, 100.0] lies more than 100000 mm from the base on an axis: no robot reaches it (a unit mistake?)
    """
    try:
        pts = np.atleast_2d(np.asarray(points, dtype=float))
    except (TypeError, ValueError) as exc:
        raise TargetError(f"{what}s must be numbers in mm: {exc}") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise TargetError(f"{what}s must be (N, 3) mm, got shape {pts.shape}")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise TargetError(f"{what} row {row}: {pts[row].tolist()} is not a finite point")
    far = np.abs(pts).max(axis=1) > MAX_TARGET_MM
    if far.any():
        row = int(np.argmax(far))
        raise TargetError(f"{what} row {row}: {pts[row].tolist()} lies more than {MAX_TARGET_MM:g} mm from the base "
                          "on an axis: no robot reaches it (a unit mistake?)")
    if surface is not None and max_distance is not None:
        refuse_far(pts, surface.project(pts), max_distance, what=what)
    return pts


def refuse_far(targets, reachable, max_distance: float | None, *, who: str = "", what: str = "target") -> None:
    """The one refusal of far targets: raise :class:`~tendonlab.errors.TargetError` naming the
    first target ``(N, 3)`` mm farther than ``max_distance`` mm from its nearest reachable point
    ``reachable`` ``(N, 3)`` mm (a surface's projection, or the tip a controller's command reaches
    on its model). ``max_distance`` None: never refuse. ``who`` (a controller's name) starts the
    message.

    Examples
    --------
    >>> refuse_far([[0, 0, 109]], [[0, 0, 110]], 10.0, who="cc")
    >>> refuse_far([[0, 0, 400]], [[0, 0, 110]], 10.0, who="cc")
    Traceback (most recent call last):
    ...
    tendonlab.errors.TargetError: cc: target row 0 [0.0, 0.0, 400.0] is 290.00 mm from the reachable workspace (limit 10 mm); pass --nearest (nearest=True) to aim at its nearest reachable point, or raise --max-distance
    """
    if max_distance is None:
        return
    pts = np.atleast_2d(np.asarray(targets, dtype=float))
    miss = np.linalg.norm(np.atleast_2d(np.asarray(reachable, dtype=float)) - pts, axis=1)
    far = miss > max_distance
    if far.any():
        row = int(np.argmax(far))
        raise TargetError(
            f"{who + ': ' if who else ''}{what} row {row} {pts[row].round(3).tolist()} is {miss[row]:.2f} mm from the "
            f"reachable workspace (limit {max_distance:g} mm); pass --nearest (nearest=True) to aim at its nearest "
            "reachable point, or raise --max-distance"
        )
