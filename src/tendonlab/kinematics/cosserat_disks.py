"""Disk-constrained tendon routing: straight tendon chords between spacer disks, forces at the disks.

Segment ``k`` carries ``disks[k]`` disks, equally spaced, the last at its end (the base plate is
disk 0). Between two disks the rod carries no tendon load, so its ODE is the plain Cosserat rod
(:func:`tendonlab.kinematics.cosserat_ode._rhs` without tendons). Every sub-segment ``j`` starts
with its own unknown internal wrench ``(n_j, m_j)`` (body frame of disk ``j``) and the residual
holds, at every disk, the balance of the rod's wrench on both sides with the tendon forces: tendon
``i`` pulls disk ``j`` with ``tau_i (t_ij - t_i,j-1)`` (``t_ij`` the unit chord from the hole in
disk ``j`` to the one in disk ``j + 1``), and its termination disk with ``-tau_i t_i,j-1``; a
tendon's length is the sum of its chords. Positions chain from disk to disk, so the unknowns are
``6 J + n`` for ``J`` sub-segments (multiple shooting in the wrench).
"""

from __future__ import annotations

import numpy as np
import torch

from tendonlab.kinematics.cosserat_ode import (
    _ELL,
    _EYE9,
    _integrate,
    _record,
    cross,
    length_residual,
    rot,
    rot_t,
    start_state,
    strain_from_wrench,
    tensions,
    wrench_from_strain,
)
from tendonlab.kinematics.cosserat_tensors import RodTensors, Shot
from tendonlab.kinematics.cosserat_tensors import param_numpy as _scalar

__all__ = ["disk_layout", "disk_start", "shoot_disks"]


def disk_layout(rod: RodTensors) -> tuple[list, list]:
    """``(segment of each sub-segment, termination disk index of each tendon)``.

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> seg_of, ends = disk_layout(CosseratRod(routing="disks").tensors())
    >>> len(seg_of), ends
    (10, [10, 10, 10])
    """
    seg_of = [k for k in range(rod.n_segments) for _ in range(rod.disks[k])]
    first = np.cumsum([0] + list(rod.disks))
    term = [int(first[rod.ends[i] + 1]) for i in range(rod.n_tendons)]
    return seg_of, term


def shoot_disks(rod: RodTensors, y: torch.Tensor, d: torch.Tensor, *, record: bool = False) -> Shot:
    """One shooting pass of disk-constrained routing (unknowns ``y`` ``(B, 6 J + n)``, see the
    module docstring; commands ``d`` ``(B, n)`` mm). Returns a :class:`~tendonlab.kinematics.
    cosserat_ode.Shot`.

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> from tendonlab.kinematics.cosserat_solve import linear_start
    >>> rod = CosseratRod(routing="disks").tensors()
    >>> d = np.zeros((1, 3))
    >>> shot = shoot_disks(rod, torch.as_tensor(linear_start(rod, d)), torch.as_tensor(d))
    >>> float(shot.residual.abs().max()) < 1e-9, shot.tip.numpy().round(3).tolist()
    (True, [[0.0, 0.0, 110.0]])
    """
    seg_of, term = disk_layout(rod)
    J = len(seg_of)
    B = y.shape[0]
    n = rod.n_tendons
    F, Ms = rod.force_scale, rod.moment_scale
    yt, dt = y.T, d.T
    z = yt[6 * J :]
    tau = tensions(rod, z)
    Y = None
    poses = []  # (p (3, B), R (9, B)) of every disk; disk 0 is the base plate
    minus = [None]  # rod wrench (body frame) arriving at disk j from below
    rec = [] if record else None
    arcs, s0 = [], 0.0
    for j, k in enumerate(seg_of):
        v, u = strain_from_wrench(F * yt[6 * j : 6 * j + 3], Ms * yt[6 * j + 3 : 6 * j + 6], rod.kse[k], rod.kbt[k])
        if Y is None:
            Y = start_state(torch.zeros((3, 1), dtype=torch.float64), _EYE9, v, u, n, B)
            poses.append((Y[0:3], Y[3:12]))
            if record:
                rec.append(Y)
                arcs.append(0.0)
        else:
            Y = torch.cat([Y[:12], torch.broadcast_to(v, (3, B)), torch.broadcast_to(u, (3, B)), Y[_ELL:]])
        steps = max(1, rod.steps[k] // rod.disks[k])
        h = rod.lengths[k] / rod.disks[k] / steps
        Y = _integrate(Y, k, rod, tau, steps, h, rec)
        if record:
            arcs += [s0 + h * (i + 1) for i in range(steps)]
        s0 = s0 + rod.lengths[k] / rod.disks[k]
        poses.append((Y[0:3], Y[3:12]))
        minus.append(wrench_from_strain(Y[12:15], Y[15:18], rod.kse[k], rod.kbt[k]))
    # Tendon holes in every disk (3, n, B), the chords between them and the tendon lengths.
    holes = [p[:, None] + rot(Rf, rod.r) for p, Rf in poses]
    chords = []
    ell = torch.zeros((n, B), dtype=y.dtype)
    for j in range(J):
        dx = holes[j + 1] - holes[j]
        ln = torch.sqrt((dx * dx).sum(0))
        chords.append(dx / ln)
        live = torch.tensor([term[i] > j for i in range(n)], dtype=y.dtype)[:, None]
        ell = ell + live * ln
    res = []
    for j in range(1, J + 1):
        Rf = poses[j][1]
        before = torch.tensor([term[i] >= j for i in range(n)], dtype=y.dtype)[:, None]
        after = torch.tensor([term[i] > j for i in range(n)], dtype=y.dtype)[:, None]
        ahead = chords[j] * after if j < J else 0.0
        pull = tau * (ahead - before * chords[j - 1])  # (3, n, B): tendon forces on disk j
        fb = (Rf.reshape(3, 3, 1, B) * pull[:, None]).sum(0)  # in disk j's frame
        mo = cross(rod.r, fb)
        if j < J:
            nplus, mplus = F * yt[6 * j : 6 * j + 3], Ms * yt[6 * j + 3 : 6 * j + 6]
        else:
            nplus, mplus = rot_t(Rf, rod.tip_force), rot_t(Rf, rod.tip_moment)
        nm, mm = minus[j]
        res += [torch.broadcast_to((nm - nplus - fb.sum(1)) / F, (3, B)), torch.broadcast_to((mm - mplus - mo.sum(1)) / Ms, (3, B))]
    res.append(length_residual(rod, z, tau, ell, dt))
    residual = torch.cat(res).T
    p, Rf = poses[-1]
    tip = (p + rot(Rf, rod.marker)).T
    shot = Shot(residual, tip, Rf.T.reshape(B, 3, 3), tau)
    if record:
        _record(shot, rec, arcs, B)
    return shot


def disk_start(rod: RodTensors, tau, z, g, Ft, Mt, rows) -> np.ndarray:
    """Unknowns ``(N, 6 J + n)`` of the straight rod with tensions ``tau`` ``(N, n)`` N (and tendon
    unknowns ``z``), gravity direction ``g``, tip force ``Ft`` and moment ``Mt`` ``(N, 3)``: each
    sub-segment starts with the wrench of the tendons that pass it and of the loads beyond it.

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod(routing="disks").tensors()
    >>> zero = np.zeros((1, 3))
    >>> y = disk_start(rod, np.zeros((1, 3)), np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0]]), zero, zero, np.arange(1))
    >>> y.shape, float(np.abs(y).max())
    ((1, 63), 0.0)
    """
    seg_of, term = disk_layout(rod)
    N = len(tau)
    r = np.broadcast_to(_scalar(rod.r, rows), (3, rod.n_tendons, N)).transpose(2, 1, 0)
    starts = []  # (s_j, length, segment) of each sub-segment
    s = np.zeros(N)
    for k in seg_of:
        Lk = np.broadcast_to(_scalar(rod.lengths[k], rows), (N,)) / rod.disks[k]
        starts.append((s.copy(), Lk, k))
        s = s + Lk
    total = s
    out = []
    e3 = np.array([0.0, 0.0, 1.0])
    for j, (sj, _, _) in enumerate(starts):
        W = np.zeros(N)
        first = np.zeros(N)
        for sa, La, ka in starts[j:]:
            wk = np.broadcast_to(_scalar(rod.weight[ka], rows), (N,))
            W += wk * La
            first += wk * La * (sa - sj + La / 2)
        passing = np.array([term[i] > j for i in range(rod.n_tendons)])
        t = tau * passing
        n_j = Ft + W[:, None] * g
        n_j[:, 2] -= t.sum(axis=1)
        m_j = Mt - np.einsum("ni,nij->nj", t, np.cross(r, e3)) + np.cross(e3, first[:, None] * g)
        m_j = m_j + np.cross((total - sj)[:, None] * e3, Ft)
        out += [n_j / rod.force_scale, m_j / rod.moment_scale]
    return np.concatenate(out + [z], axis=1)
