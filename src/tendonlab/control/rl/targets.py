"""Where the targets of the reaching episodes come from: a fixed point, or the reachable set.

A sampler draws ``(N, 3)`` targets in mm from a ``numpy.random.Generator``. Training and
evaluation draw from separate generators, so evaluation targets are never training targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tendonlab.kinematics.base import ForwardMap, KinematicModel


class TargetSampler:
    """Draws targets ``(N, 3)`` mm in the frame the robot measures in.

    Examples
    --------
    >>> sampler = FixedTarget((0.0, 0.0, 110.0))                 # a subclass: sample(rng, n) and to_dict()
    >>> isinstance(sampler, TargetSampler), sampler.sample(np.random.default_rng(0), 2).shape
    (True, (2, 3))
    """

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:  # pragma: no cover - interface
        """``n`` targets ``(n, 3)`` mm drawn with ``rng``."""
        raise NotImplementedError

    def to_dict(self) -> dict:  # pragma: no cover - interface
        """The sampler's kind and settings, JSON-ready (for run metadata)."""
        raise NotImplementedError


@dataclass(frozen=True)
class FixedTarget(TargetSampler):
    """One target for every episode (the thesis trains on one, set at the start).

    Examples
    --------
    >>> FixedTarget((0, 0, 110)).sample(np.random.default_rng(0), 2)
    array([[  0.,   0., 110.],
           [  0.,   0., 110.]])
    >>> FixedTarget((0, 0, 110)).to_dict()
    {'type': 'fixed', 'point_mm': [0.0, 0.0, 110.0]}
    """

    point: tuple[float, float, float]

    def __post_init__(self) -> None:
        p = np.asarray(self.point, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"fixed target must be 3 finite coordinates in mm, got {self.point}")
        object.__setattr__(self, "point", tuple(float(v) for v in p))

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """The point, ``n`` times: ``(n, 3)`` mm."""
        return np.tile(np.asarray(self.point), (n, 1))

    def to_dict(self) -> dict:
        """``{"type": "fixed", "point_mm": [x, y, z]}``."""
        return {"type": "fixed", "point_mm": list(self.point)}


@dataclass(frozen=True)
class ReachableTargets(TargetSampler):
    """Tips of random canonical commands on a forward map (a model or a data twin): one random
    cable at zero, the others uniform.

    That is the thesis's dataset rule (at least one cable at zero), so the targets cover the
    model's reachable surface from the straight pose to the rail limits.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> sampler = ReachableTargets(ConstantCurvature())
    >>> sampler.commands(np.random.default_rng(0), 4).min(axis=1)         # one cable at zero
    array([0., 0., 0., 0.])
    >>> np.round(sampler.sample(np.random.default_rng(0), 2), 2)          # (2, 3) mm
    array([[  2.41,  41.83,  95.97],
           [ 49.83, -27.73,  82.8 ]])
    """

    model: ForwardMap
    n_cables: int = 3
    max_displacement: float = 10.0

    def commands(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``(n, n_cables)`` mm: uniform pulls on the rail with one random cable at zero."""
        d = rng.uniform(0.0, self.max_displacement, (n, self.n_cables))
        d[np.arange(n), rng.integers(0, self.n_cables, n)] = 0.0
        return d

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """The model's tips ``(n, 3)`` mm of :meth:`commands`."""
        return np.asarray(self.model.forward(self.commands(rng, n)), dtype=float).reshape(n, 3)

    def to_dict(self) -> dict:
        """``{"type": "reachable", "model": ..., "max_displacement_mm": ...}``: a kinematic model's
        ``to_dict()``, else the map's type name (a data twin)."""
        model = self.model.to_dict() if isinstance(self.model, KinematicModel) else type(self.model).__name__
        return {"type": "reachable", "model": model, "max_displacement_mm": self.max_displacement}


@dataclass(frozen=True)
class PointSetTargets(TargetSampler):
    """Targets drawn (with replacement) from given points ``(M, 3)`` mm, e.g. held-out measured tips.

    Examples
    --------
    >>> sampler = PointSetTargets(np.array([[0.0, 0.0, 110.0], [1.0, 2.0, 100.0]]))
    >>> sampler.sample(np.random.default_rng(0), 3).shape, sampler.to_dict()
    ((3, 3), {'type': 'points', 'count': 2})
    >>> PointSetTargets(np.zeros((0, 3)))
    Traceback (most recent call last):
    ...
    ValueError: target points must be a non-empty finite (M, 3) array, got shape (0, 3)
    """

    points: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 or not np.isfinite(p).all():
            raise ValueError(f"target points must be a non-empty finite (M, 3) array, got shape {p.shape}")
        object.__setattr__(self, "points", p)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` of the points ``(n, 3)`` mm, drawn uniformly with replacement."""
        return self.points[rng.integers(0, len(self.points), n)]

    def to_dict(self) -> dict:
        """``{"type": "points", "count": M}``."""
        return {"type": "points", "count": int(len(self.points))}


@dataclass(frozen=True)
class MixedTargets(TargetSampler):
    """Targets that teach an agent the whole reachable volume and what to do off it.

    ``surface`` of the draws are tips of canonical commands (:class:`ReachableTargets`), the rest
    tips of commands uniform in the rail cube (every cable pulled: a compressed backbone, below
    the surface); every target is then moved by Gaussian noise of ``jitter_mm`` per axis, so some
    lie just off the reachable set and the agent learns to settle on the nearest point.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> sampler = MixedTargets(ConstantCurvature(), jitter_mm=0.1)
    >>> sampler.sample(np.random.default_rng(0), 4).shape                   # (4, 3) mm
    (4, 3)
    >>> sampler.to_dict()
    {'type': 'mixed', 'surface_fraction': 0.5, 'jitter_mm': 0.1, 'max_displacement_mm': 10.0}
    """

    model: ForwardMap
    n_cables: int = 3
    max_displacement: float = 10.0
    surface: float = 0.5
    jitter_mm: float = 0.2

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` targets ``(n, 3)`` mm: surface and volume tips, jittered (see the class docstring)."""
        d = rng.uniform(0.0, self.max_displacement, (n, self.n_cables))
        canonical = rng.random(n) < self.surface
        rows = np.flatnonzero(canonical)
        d[rows, rng.integers(0, self.n_cables, len(rows))] = 0.0
        tips = np.asarray(self.model.forward(d), dtype=float).reshape(n, 3)
        return tips + rng.normal(0.0, self.jitter_mm, (n, 3)) if self.jitter_mm else tips

    def to_dict(self) -> dict:
        """``{"type": "mixed", ...}`` with the surface fraction, the jitter (mm) and the rail (mm)."""
        return {"type": "mixed", "surface_fraction": self.surface, "jitter_mm": self.jitter_mm, "max_displacement_mm": self.max_displacement}
