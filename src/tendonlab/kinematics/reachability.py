"""The reachable set of a robot: distances of targets to it and nearest reachable points.

The distance of a target to the nearest reachable point is the part of any following error that
no controller can remove (its "reachability floor"). All points are ``(N, 3)`` mm in the frame of
the model or data the surface was built from.
"""

from __future__ import annotations

import numpy as np

from tendonlab.errors import DatasetError
from tendonlab.kinematics.canonical import canonical_step
from tendonlab.kinematics.grid import action_grid

__all__ = ["ReachableSurface", "check_targets"]


class ReachableSurface:
    """The reachable set of a robot, for distances and nearest reachable points.

    Two kinds:

    * ``ReachableSurface.from_model(model)``: a model with ``inverse(p, on_miss="project")``
      (constant curvature): the exact nearest point on the canonical surface.
    * ``ReachableSurface.from_points(tips)``: a dense sample of reachable tips ``(M, 3)`` mm (the
      measured data, or a fine sampling of a twin or model). The nearest reachable point is the
      projection onto the plane fitted through the ``k`` nearest samples, which averages the
      measurement noise of the samples and removes the grid's gaps; a target beyond the sampled
      patch (outside the workspace) falls back to its nearest sample.
    """

    def __init__(self, *, model=None, tips: np.ndarray | None = None, k: int = 12, forward=None, actions=None, rails=None, jacobian=None) -> None:
        if (model is None) == (tips is None):
            raise ValueError("ReachableSurface: give exactly one of model= or tips=")
        self.model = model
        self.k = k
        self._tree = None
        self.forward = forward
        self.actions = None if actions is None else np.asarray(actions, dtype=float)
        self.rails = rails
        self.jacobian = jacobian
        if tips is not None:
            from scipy.spatial import cKDTree

            self.tips = np.asarray(tips, dtype=float)
            if self.tips.ndim != 2 or self.tips.shape[1] != 3 or len(self.tips) < k:
                raise ValueError(f"ReachableSurface: tips must be (M >= {k}, 3) mm, got {self.tips.shape}")
            self._tree = cKDTree(self.tips)

    @classmethod
    def from_model(cls, model, *, step: float = 0.5, starts: int = 4) -> "ReachableSurface":
        """The model's surface. With ``model.jacobian``, the nearest point is polished by
        Gauss-Newton on the model (until the residual is normal to the surface) from the model's
        own projection and from the ``starts`` nearest tips of the canonical grid at ``step`` mm,
        keeping the best: the analytic projection alone can stop short near the straight pose."""
        if not hasattr(model, "jacobian"):
            return cls(model=model)
        grid = action_grid(model.rails.n_cables, step, model.rails.max_displacement)
        surf = cls(tips=np.asarray(model.forward(grid)), k=starts, forward=model.forward, actions=grid, rails=model.rails, jacobian=model.jacobian)
        surf.model_inverse = model.inverse
        return surf

    @classmethod
    def from_points(cls, tips, k: int = 12) -> "ReachableSurface":
        return cls(tips=tips, k=k)

    @classmethod
    def from_forward(cls, forward, actions, tips, rails, *, starts: int = 16) -> "ReachableSurface":
        """The exact reachable set of a noise-free ``forward`` map (a data twin's ``predict``).

        ``actions``/``tips``: samples of it (the measured grid) to start from; the nearest point
        is refined by Gauss-Newton on ``forward`` from the ``starts`` nearest samples, keeping the
        best: a measured surface can have steps (drift during collection), so the nearest
        reachable point is searched, not assumed from a smooth fit.
        """
        return cls(tips=tips, k=starts, forward=forward, actions=actions, rails=rails)

    def project(self, points) -> np.ndarray:
        """Nearest reachable points ``(N, 3)`` mm for ``points`` ``(N, 3)`` mm."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if not np.isfinite(pts).all():
            row = int(np.argmax(~np.isfinite(pts).all(axis=1)))
            raise DatasetError(f"point {row} {pts[row].tolist()} is not finite")
        if self.model is not None:
            return np.asarray(self.model.forward(self.model.inverse(pts, on_miss="project")))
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
        _, idx = self._tree.query(pts, k=self.k)
        idx = np.atleast_2d(idx.reshape(len(pts), -1))
        d = self.actions[idx].copy()  # (N, starts, n)
        inverse = getattr(self, "model_inverse", None)
        if inverse is not None:
            d = np.concatenate([d, np.asarray(inverse(pts, on_miss="project"))[:, None, :]], axis=1)
        starts = d.shape[1]
        n = d.shape[2]
        d = d.reshape(-1, n)
        target = np.repeat(pts, starts, axis=0)
        limit = self.rails.max_displacement
        for _ in range(iterations):
            tip = self.forward(d)
            if self.jacobian is not None:
                new = canonical_step(d, np.asarray(self.jacobian(d)), target - tip, self.rails, damping=1e-9)
                d = self._backtrack(d, new, tip, target)
                continue
            J = np.empty((len(d), 3, n))
            for j in range(n):
                e = np.zeros(n)
                e[j] = h
                # One-sided differences that stay on the rails, then canonical again.
                sign = np.where(d[:, j] + h <= limit, 1.0, -1.0)
                moved = d + sign[:, None] * e
                moved = moved - moved.min(axis=1, keepdims=True)
                J[:, :, j] = (self.forward(moved) - tip) / (sign[:, None] * h)
            d = self._backtrack(d, canonical_step(d, J, target - tip, self.rails), tip, target)
        reached = self.forward(d).reshape(len(pts), starts, 3)
        best = np.argmin(np.linalg.norm(reached - pts[:, None, :], axis=2), axis=1)
        if actions:
            return d.reshape(len(pts), starts, n)[np.arange(len(pts)), best]
        return reached[np.arange(len(pts)), best]

    def _backtrack(self, d, new, tip, target, tries: int = 6):
        """Keep a Gauss-Newton step only where it brings the tip closer; else halve it."""
        old = np.linalg.norm(tip - target, axis=1)
        out = d.copy()
        todo = np.ones(len(d), dtype=bool)
        for _ in range(tries):
            cand = new[todo]
            cand = cand - cand.min(axis=1, keepdims=True)
            better = np.linalg.norm(self.forward(cand) - target[todo], axis=1) < old[todo]
            rows = np.flatnonzero(todo)
            out[rows[better]] = cand[better]
            todo[rows[better]] = False
            if not todo.any():
                break
            new = new.copy()
            new[todo] = 0.5 * (new[todo] + d[todo])
        return out

    def distance(self, points) -> np.ndarray:
        """``(N,)`` mm: distance of each point to the reachable workspace (its error floor)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return np.linalg.norm(self.project(pts) - pts, axis=1)


def check_targets(points, surface: ReachableSurface | None = None, *, max_distance: float | None = None, what: str = "target") -> np.ndarray:
    """Refuse NaN targets, and with ``surface`` and ``max_distance``, targets farther than that.

    The error names the row (0-based), the point, its distance and the limit.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise DatasetError(f"{what}s must be (N, 3) mm, got shape {pts.shape}")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise DatasetError(f"{what} row {row}: {pts[row].tolist()} is not a finite point")
    if surface is not None and max_distance is not None:
        dist = surface.distance(pts)
        far = dist > max_distance
        if far.any():
            row = int(np.argmax(far))
            raise DatasetError(
                f"{what} row {row}: {pts[row].round(3).tolist()} is {dist[row]:.2f} mm outside the reachable "
                f"workspace (limit {max_distance:g} mm); pass the nearest-reachable option to use its projection"
            )
    return pts
