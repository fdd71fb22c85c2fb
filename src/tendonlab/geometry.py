"""Rigid transforms between frames, and cable labellings: the one implementation of each.

* :class:`RigidTransform`: ``p_to = R @ p_from + t`` (mm), fitted to corresponding points by
  Kabsch's method. The calibration of a model to measured data (``T_tracker_base``) and the frame
  an RL agent fits on a measured robot are both one.
* :class:`CableOrder`: which robot cable (data column) drives each model cable. A mirrored
  labelling mirrors the bends, which no rotation can undo, so frame fits search over labellings.

Points are ``(..., 3)`` mm, batch-first; displacements ``(..., n_cables)`` mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CableOrder", "RigidTransform"]


@dataclass(frozen=True)
class RigidTransform:
    """``p_to = rotation @ p_from + translation``: ``rotation`` ``(3, 3)`` proper, ``translation``
    ``(3,)`` mm.

    Examples
    --------
    >>> T = RigidTransform(np.eye(3), np.array([0.0, 0.0, 5.0]))
    >>> T.apply([[1.0, 2.0, 3.0]]).tolist()
    [[1.0, 2.0, 8.0]]
    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=float)
        t = np.asarray(self.translation, dtype=float)
        if R.shape != (3, 3) or not np.isfinite(R).all():
            raise ValueError(f"rotation must be a finite 3x3 matrix, got shape {R.shape}")
        if t.shape != (3,) or not np.isfinite(t).all():
            raise ValueError(f"translation must be 3 finite mm, got {t.tolist()}")
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> RigidTransform:
        """The transform that changes nothing."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def fit(cls, source, target) -> RigidTransform:
        """Kabsch: the rigid transform minimising ``sum |R @ source_i + t - target_i|^2``.

        ``source``, ``target``: ``(N, 3)`` corresponding points in mm, N >= 3, not collinear. No
        scaling; ``R`` is a proper rotation (a reflection is never returned).
        """
        src = np.asarray(source, dtype=float)
        dst = np.asarray(target, dtype=float)
        if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
            raise ValueError(f"rigid fit: need two (N >= 3, 3) arrays of corresponding points, got {src.shape} and {dst.shape}")
        sc, dc = src.mean(axis=0), dst.mean(axis=0)
        H = (src - sc).T @ (dst - dc)
        U, _, Vt = np.linalg.svd(H)
        D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0)])
        R = Vt.T @ D @ U.T
        return cls(R, dc - R @ sc)

    def apply(self, points) -> np.ndarray:
        """Points ``(..., 3)`` mm from the source frame into the target frame."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def apply_inverse(self, points) -> np.ndarray:
        """Points ``(..., 3)`` mm from the target frame back into the source frame."""
        return (np.asarray(points, dtype=float) - self.translation) @ self.rotation

    def inverse(self) -> RigidTransform:
        """The transform the other way round."""
        return RigidTransform(self.rotation.T, -self.rotation.T @ self.translation)

    @property
    def matrix(self) -> np.ndarray:
        """``(4, 4)`` homogeneous matrix (translation in mm)."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.translation
        return T

    def residuals(self, source, target) -> np.ndarray:
        """``(N, 3)`` mm: ``apply(source) - target``."""
        return self.apply(source) - np.asarray(target, dtype=float)

    def rms(self, source, target) -> float:
        """Root-mean-square distance (mm) of the transformed ``source`` points to ``target``."""
        r = self.residuals(source, target)
        return float(np.sqrt(np.mean(np.sum(r * r, axis=-1))))


@dataclass(frozen=True)
class CableOrder:
    """``order[k]``: the robot cable (data column, 0-based) that drives model cable ``k``.

    Examples
    --------
    >>> CableOrder((0, 2, 1)).to_model(np.array([1.0, 2.0, 3.0])).tolist()
    [1.0, 3.0, 2.0]
    """

    order: tuple[int, ...]
    _inverse: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        order = tuple(int(k) for k in self.order)
        if sorted(order) != list(range(len(order))):
            raise ValueError(f"cable order {list(order)} is not an ordering of the cables 0..{len(order) - 1}")
        object.__setattr__(self, "order", order)
        object.__setattr__(self, "_inverse", np.argsort(order))

    @classmethod
    def identity(cls, n_cables: int) -> CableOrder:
        """Robot cable k drives model cable k."""
        return cls(tuple(range(n_cables)))

    @property
    def n_cables(self) -> int:
        """Number of cables the order relabels."""
        return len(self.order)

    def to_model(self, d) -> np.ndarray:
        """Displacements ``(..., n)`` mm in robot cable order -> in model cable order."""
        return np.asarray(d, dtype=float)[..., list(self.order)]

    def to_robot(self, m) -> np.ndarray:
        """Displacements ``(..., n)`` mm in model cable order -> in robot cable order."""
        return np.asarray(m, dtype=float)[..., self._inverse]

    def jacobian_to_robot(self, J) -> np.ndarray:
        """A Jacobian ``(..., 3, n)`` with respect to model cables -> with respect to robot cables."""
        return np.asarray(J, dtype=float)[..., self._inverse]
