"""The data of a tendon-driven Cosserat rod as torch tensors, and the result of one shooting pass
(:mod:`tendonlab.kinematics.cosserat_ode` integrates them)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

__all__ = ["RodTensors", "Shot", "param_numpy", "resample_backbone", "unknown_count"]


@dataclass
class RodTensors:
    """A rod as torch tensors whose last axis is 1 (shared) or the batch ``B``.

    Per segment ``k``: ``lengths[k]`` (mm, ``()`` or ``(B,)``), ``steps[k]`` (RK4 steps),
    ``kse[k]`` (GA, GA, EA in N) and ``kbt[k]`` (EI, EI, GJ in N mm^2), each ``(3, 1 | B)``,
    ``weight[k]`` (N/mm, ``()`` or ``(B,)``) and ``disks[k]`` (0: fully constrained; else the
    number of disks, the last one at the segment's end). Per tendon: ``r`` ``(3, n, 1 | B)``
    offsets (mm, z = 0), ``ends[i]`` its segment, ``compliance`` and ``slack`` ``(n, 1 | B)`` (mm/N,
    mm). ``gravity``, ``tip_force``, ``tip_moment``, ``marker`` ``(3, 1 | B)`` (unit direction, N,
    N mm in the base frame; mm in the tip frame). ``force_scale`` (N), ``moment_scale`` (N mm)
    and ``length_scale`` (mm) make the unknowns and residuals dimensionless; ``can_push``: tendons
    take negative tension too (no slack).

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> rod.n_tendons, rod.n_segments, tuple(rod.r.shape), rod.batched
    (3, 1, (3, 3, 1), False)
    """

    lengths: list
    steps: list
    kse: list
    kbt: list
    weight: list
    disks: list
    r: torch.Tensor
    ends: tuple
    compliance: torch.Tensor
    slack: torch.Tensor
    gravity: torch.Tensor
    tip_force: torch.Tensor
    tip_moment: torch.Tensor
    marker: torch.Tensor
    force_scale: float
    moment_scale: float
    length_scale: float
    can_push: bool = False
    compliance_gain: torch.Tensor | None = None

    def __post_init__(self) -> None:
        # mm per unit of a slack tendon's unknown: about its compliance when taut (continuous slope).
        if self.compliance_gain is None:
            r2 = (self.r * self.r).sum(0)  # (n, 1 | B)
            rows = []
            for i in range(self.n_tendons):
                g = self.compliance[i]
                for k in range(self.ends[i] + 1):
                    g = g + self.lengths[k] * (1.0 / self.kse[k][2] + r2[i] / self.kbt[k][0])
                rows.append(g)
            self.compliance_gain = torch.stack([torch.broadcast_to(x, torch.broadcast_shapes(*(t.shape for t in rows))) for x in rows])
        self._index = {k: torch.tensor(self.active(k), dtype=torch.long) for k in range(self.n_segments)}

    @property
    def n_tendons(self) -> int:
        """Number of tendons, all segments."""
        return len(self.ends)

    @property
    def n_segments(self) -> int:
        """Number of segments."""
        return len(self.lengths)

    def path_length(self, i: int):
        """Reference (straight, unloaded) length of tendon ``i`` in the rod, mm."""
        return sum(self.lengths[k] for k in range(self.ends[i] + 1))

    def active(self, k: int) -> list:
        """Indices of the tendons that run through segment ``k``."""
        return [i for i, e in enumerate(self.ends) if e >= k]

    def take(self, rows) -> RodTensors:
        """The rod of the configurations ``rows`` (per-configuration parameters indexed, shared kept)."""
        if not self.batched:
            return self
        idx = torch.as_tensor(np.asarray(rows), dtype=torch.long)

        def pick(x):
            if isinstance(x, torch.Tensor):
                return x[..., idx] if x.ndim and x.shape[-1] > 1 else x
            if isinstance(x, (list, tuple)):
                return type(x)(pick(e) for e in x)
            return x

        return RodTensors(**{f.name: pick(getattr(self, f.name)) for f in fields(self)})

    @classmethod
    def concat(cls, rods: list, counts: list) -> RodTensors:
        """One rod of ``sum(counts)`` configurations: ``counts[j]`` configurations of ``rods[j]``
        (rods of the same structure; every parameter becomes per configuration)."""

        def join(xs):
            x0 = xs[0]
            if isinstance(x0, torch.Tensor):
                parts = []
                for x, c in zip(xs, counts):
                    shape = (*x.shape[:-1], c) if x.ndim else (c,)
                    parts.append(torch.broadcast_to(x if x.ndim else x.reshape(1), shape) if x.ndim == 0 or x.shape[-1] == 1 else x)
                return torch.cat(parts, dim=-1)
            if isinstance(x0, (list, tuple)) and x0 and isinstance(x0[0], torch.Tensor):
                return type(x0)(join([x[i] for x in xs]) for i in range(len(x0)))
            return x0

        return cls(**{f.name: join([getattr(r, f.name) for r in rods]) for f in fields(cls)})

    @property
    def batched(self) -> bool:
        """Whether any parameter differs between configurations (a last axis longer than 1)."""

        def any_batched(x):
            if isinstance(x, torch.Tensor):
                return bool(x.ndim and x.shape[-1] > 1)
            if isinstance(x, (list, tuple)):
                return any(any_batched(e) for e in x)
            return False

        return any(any_batched(getattr(self, f.name)) for f in fields(self) if f.name != "compliance_gain")

    def subsegments(self) -> int:
        """Number of disk-to-disk sub-segments (disk-constrained routing), else 0."""
        return sum(self.disks) if self.disks[0] else 0


def unknown_count(rod: RodTensors) -> int:
    """Number of shooting unknowns: 6 per (sub-)segment start of the rod, plus one per tendon.

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> unknown_count(CosseratRod().tensors()), unknown_count(CosseratRod(routing="disks").tensors())
    (9, 63)
    """
    return 6 * max(rod.subsegments(), 1) + rod.n_tendons


@dataclass
class Shot:
    """One shooting pass: ``residual`` ``(B, k)``, ``tip`` ``(B, 3)`` mm (marker point),
    ``rotation`` ``(B, 3, 3)`` at the tip, ``tension`` ``(n, B)`` N, ``nodes`` ``(B, K, 3)`` mm and
    ``tangents`` ``(B, K, 3)`` (dp/ds) at the grid points from base to tip, ``arc`` ``(K, B)``
    their reference arc lengths (mm).

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> from tendonlab.kinematics.cosserat_solve import linear_start, shoot
    >>> rod = CosseratRod().tensors()
    >>> d = np.zeros((1, 3))
    >>> shot = shoot(rod, torch.as_tensor(linear_start(rod, d)), torch.as_tensor(d))
    >>> tuple(shot.residual.shape), shot.tip.numpy().round(3).tolist()
    ((1, 9), [[0.0, 0.0, 110.0]])
    """

    residual: torch.Tensor
    tip: torch.Tensor
    rotation: torch.Tensor
    tension: torch.Tensor
    nodes: torch.Tensor | None = None
    tangents: torch.Tensor | None = None
    arc: torch.Tensor | None = None


def param_numpy(x, rows):
    """A parameter tensor (last axis 1 or ``B``, or a scalar) as numpy, indexed by ``rows`` when
    it is per configuration.

    Examples
    --------
    >>> import torch
    >>> param_numpy(torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64), [0, 2])
    array([[1., 3.]])
    >>> param_numpy(torch.tensor([[5.0]], dtype=torch.float64), [0, 2])
    array([[5.]])
    """
    a = x.detach().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, dtype=float)
    if a.ndim and a.shape[-1] > 1:
        a = a[..., rows]
    return a


def resample_backbone(shot: Shot, points: int) -> np.ndarray:
    """``points`` positions ``(B, points, 3)`` mm at equal fractions of the reference arc length,
    from a recorded :class:`Shot`'s grid points (cubic Hermite with the recorded tangents).

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> from tendonlab.kinematics.cosserat_solve import linear_start, shoot
    >>> rod = CosseratRod().tensors()
    >>> d = np.zeros((1, 3))
    >>> shot = shoot(rod, torch.as_tensor(linear_start(rod, d)), torch.as_tensor(d), record=True)
    >>> resample_backbone(shot, 3).round(3).tolist()
    [[[0.0, 0.0, 0.0], [0.0, 0.0, 55.0], [0.0, 0.0, 110.0]]]
    """
    nodes, tang = shot.nodes.numpy(), shot.tangents.numpy()
    arc = shot.arc.numpy().T  # (B, K)
    out = np.empty((len(nodes), points, 3))
    for b in range(len(nodes)):
        keep = np.r_[True, np.diff(arc[b]) > 0]  # a segment's end is recorded twice
        s_all, P, V = arc[b][keep], nodes[b][keep], tang[b][keep]
        q = np.linspace(0.0, s_all[-1], points)
        i = np.clip(np.searchsorted(s_all, q, side="right") - 1, 0, len(s_all) - 2)
        h = (s_all[i + 1] - s_all[i])[:, None]
        t = (q - s_all[i])[:, None] / h
        out[b] = ((2 * t**3 - 3 * t**2 + 1) * P[i] + (t**3 - 2 * t**2 + t) * h * V[i]
                  + (-2 * t**3 + 3 * t**2) * P[i + 1] + (t**3 - t**2) * h * V[i + 1])
    return out
