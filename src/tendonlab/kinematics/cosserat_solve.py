"""The boundary-value problem of a tendon-driven Cosserat rod: starts, Newton, Jacobians.

:func:`solve_rod` finds the shooting unknowns (base wrench and tendon unknowns, see
:mod:`tendonlab.kinematics.cosserat_ode`) of a batch of displacement commands with the library's
one solver (:func:`tendonlab.kinematics.solver.solve`: damped Gauss-Newton with backtracking,
here Newton on a square system), each Jacobian of the shooting map computed in one batched pass
(finite differences stacked along the batch). :func:`linear_start` is the closed-form solution of
the straight rod (exact for parallel tendons without external load: constant curvature), the
default start; a previous solution is a better one along a path or grid (warm start).

:func:`sensitivities` differentiates a converged solution by the implicit function theorem with
reverse-mode automatic differentiation: ``dy/dd = -(dF/dy)^-1 dF/dd`` for the commands.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from tendonlab.kinematics.cosserat_disks import disk_start, shoot_disks
from tendonlab.kinematics.cosserat_ode import shoot_fully
from tendonlab.kinematics.cosserat_tensors import RodTensors, Shot, unknown_count
from tendonlab.kinematics.cosserat_tensors import param_numpy as _scalar
from tendonlab.kinematics.solver import solve

__all__ = ["RodSolution", "coarser", "fd_sensitivities", "linear_start", "patch_rows", "sensitivities", "shoot", "shooting_jacobian", "solve_rod"]

#: Rows per shooting pass (temporaries of a few MiB stay in cache).
CHUNK = 2048
#: Finite-difference step of the Newton Jacobian (dimensionless unknowns).
FD_STEP = 1e-7
#: Damping of the Newton steps (the Jacobian's entries are of order 1): Newton in all but name.
NEWTON_DAMPING = 1e-12


def shoot(rod: RodTensors, y: torch.Tensor, d: torch.Tensor, *, record: bool = False) -> Shot:
    """One shooting pass of either routing (see :func:`~tendonlab.kinematics.cosserat_ode.shoot_fully`).

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> d = np.array([[0.0, 2.0, 0.0]])
    >>> sol = solve_rod(rod, d)
    >>> shot = shoot(rod, torch.as_tensor(sol.unknowns), torch.as_tensor(d))
    >>> shot.tip.numpy().round(2).tolist(), bool(float(shot.residual.abs().max()) < 1e-9)
    ([[-12.55, -7.25, 108.04]], True)
    """
    return shoot_disks(rod, y, d, record=record) if rod.disks[0] else shoot_fully(rod, y, d, record=record)


@dataclass
class RodSolution:
    """Solved configurations: ``unknowns`` ``(N, m)``, ``residual`` ``(N, m)`` (dimensionless),
    ``converged`` ``(N,)``, ``iterations`` ``(N,)``, ``tension`` ``(N, n)`` N, ``tip`` ``(N, 3)`` mm
    and ``tangent`` ``(N, m, n)``: ``dy/dd`` where a Jacobian was computed (else NaN).

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> sol = CosseratRod().solve([[0.0, 2.0, 0.0]])
    >>> sol.converged.tolist(), sol.tip.round(2).tolist(), sol.tension.shape
    ([True], [[-12.55, -7.25, 108.04]], (1, 3))
    """

    unknowns: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    tension: np.ndarray
    tip: np.ndarray
    tangent: np.ndarray | None = None


def _t(a) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64)


def _chunked(rod: RodTensors, y: np.ndarray, d: np.ndarray, rows: np.ndarray, fn):
    """``fn(shot)`` over chunks of the batch, concatenated (numpy)."""
    out = []
    for start in range(0, len(y), CHUNK):
        sl = slice(start, start + CHUNK)
        part = rod.take(rows[sl])
        out.append(fn(shoot(part, _t(y[sl]), _t(d[sl]))))
    return np.concatenate(out) if out else np.empty((0,))


def _fd_jacobian(rod: RodTensors, y: np.ndarray, d: np.ndarray, rows: np.ndarray, *, with_tip: bool = False):
    """``dF/dy`` ``(M, m, m)`` (and ``dtip/dy`` ``(M, 3, m)`` with ``with_tip``): forward
    differences, the perturbed copies stacked along the batch."""
    M, m = y.shape
    per = max(1, CHUNK // (m + 1))
    J = np.empty((M, m, m))
    Jt = np.empty((M, 3, m)) if with_tip else None
    for start in range(0, M, per):
        sl = slice(start, start + per)
        ys = y[sl]
        k = len(ys)
        stack = np.repeat(ys[:, None, :], m + 1, axis=1)
        stack[:, 1:, :] += FD_STEP * np.eye(m)[None]
        part = rod.take(np.repeat(rows[sl], m + 1))
        shot = shoot(part, _t(stack.reshape(-1, m)), _t(np.repeat(d[sl], m + 1, axis=0)))
        r = shot.residual.numpy().reshape(k, m + 1, -1)
        J[sl] = ((r[:, 1:, :] - r[:, :1, :]) / FD_STEP).transpose(0, 2, 1)
        if with_tip:
            tp = shot.tip.numpy().reshape(k, m + 1, 3)
            Jt[sl] = ((tp[:, 1:, :] - tp[:, :1, :]) / FD_STEP).transpose(0, 2, 1)
    return (J, Jt) if with_tip else J


def shooting_jacobian(rod: RodTensors, y: np.ndarray, d: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """``dF/dy`` ``(M, m, m)`` of the shooting residual at unknowns ``y`` ``(M, m)``, commands ``d``.

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> d = np.zeros((1, 3))
    >>> shooting_jacobian(rod, linear_start(rod, d), d).shape
    (1, 9, 9)
    """
    rows = np.arange(len(y)) if rows is None else rows
    return _fd_jacobian(rod, np.asarray(y, dtype=float), np.asarray(d, dtype=float), rows)


def linear_start(rod: RodTensors, d: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """Unknowns ``(N, m)`` of the straight, linearly elastic rod for commands ``d`` ``(N, n)`` mm.

    Tendon ``i`` shortens by ``sum_j C_ij tau_j`` with ``C_ij = sum_k L_k (1/EA_k + r_i.r_j/EI_k)``
    over the segments both run through, plus its compliance on the diagonal; the tensions solve
    that linear complementarity problem (``tau >= 0``, slack where the path shortens more than the
    pull) by an active-set iteration. The base wrench is what the tendons and the loads of the
    straight rod put on it.

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> y = linear_start(rod, np.array([[0.0, 2.0, 0.0]]))
    >>> y.shape, bool(np.all(y[:, 6:] >= 0))
    ((1, 9), True)
    """
    d = np.atleast_2d(np.asarray(d, dtype=float))
    N, n = d.shape
    rows = np.arange(N) if rows is None else rows
    r = np.broadcast_to(_scalar(rod.r, rows), (3, n, N)).transpose(2, 1, 0)  # (N, n, 3)
    ends = np.asarray(rod.ends)
    dots = np.einsum("nia,nja->nij", r, r)
    C = np.zeros((N, n, n))
    for k in range(rod.n_segments):
        Lk = np.broadcast_to(_scalar(rod.lengths[k], rows), (N,))
        EA = np.broadcast_to(_scalar(rod.kse[k], rows)[2], (N,))
        EI = np.broadcast_to(_scalar(rod.kbt[k], rows)[0], (N,))
        both = (ends[:, None] >= k) & (ends[None, :] >= k)
        C += both[None] * (Lk[:, None, None] * (1.0 / EA[:, None, None] + dots / EI[:, None, None]))
    comp = np.broadcast_to(_scalar(rod.compliance, rows), (n, N)).T
    C[:, np.arange(n), np.arange(n)] += comp
    target = d - np.broadcast_to(_scalar(rod.slack, rows), (n, N)).T
    if rod.can_push:
        tau = np.linalg.solve(C, target[..., None])[..., 0]
    else:
        active = target > 0
        tau = np.zeros_like(target)
        for _ in range(2 * n + 2):
            A = np.where(active[:, :, None] & active[:, None, :], C, 0.0)
            A[:, np.arange(n), np.arange(n)] = np.where(active, A[:, np.arange(n), np.arange(n)], 1.0)
            tau = np.linalg.solve(A, np.where(active, target, 0.0)[..., None])[..., 0]
            e = np.einsum("nij,nj->ni", C, tau) - target
            new = (active & (tau > 0)) | (~active & (e < 0))
            if (new == active).all():
                break
            active = new
        tau = np.where(active, np.maximum(tau, 0.0), 0.0)
    F = rod.force_scale
    e = np.einsum("nij,nj->ni", C, tau) - target
    gain = np.broadcast_to(_scalar(rod.compliance_gain, rows), (n, N)).T
    z = np.where(tau > 0, tau / F, -np.maximum(e, 0.0) / (F * gain)) if not rod.can_push else tau / F
    # Base wrench of the straight rod: tendons compress it and bend it; loads add theirs.
    g, Ft, Mt = (np.broadcast_to(_scalar(x, rows), (3, N)).T for x in (rod.gravity, rod.tip_force, rod.tip_moment))
    W = np.zeros(N)  # total weight (N)
    first = np.zeros(N)  # first moment of the weight about the base (N mm)
    s0 = np.zeros(N)
    for k in range(rod.n_segments):
        Lk = np.broadcast_to(_scalar(rod.lengths[k], rows), (N,))
        wk = np.broadcast_to(_scalar(rod.weight[k], rows), (N,))
        W += wk * Lk
        first += wk * Lk * (s0 + Lk / 2)
        s0 = s0 + Lk
    e3 = np.array([0.0, 0.0, 1.0])
    n0 = Ft + W[:, None] * g
    n0[:, 2] -= tau.sum(axis=1)
    m0 = Mt - np.einsum("ni,nij->nj", tau, np.cross(r, e3)) + np.cross(e3, first[:, None] * g) + np.cross(s0[:, None] * e3, Ft)
    if rod.disks[0]:
        return disk_start(rod, tau, z, g, Ft, Mt, rows)
    return np.concatenate([n0 / F, m0 / rod.moment_scale, z], axis=1)


def solve_rod(
    rod: RodTensors,
    d,
    *,
    start: np.ndarray | None = None,
    tolerance: float = 1e-11,
    max_iterations: int = 40,
) -> RodSolution:
    """Solve the boundary-value problem of commands ``d`` ``(N, n)`` mm.

    ``start`` ``(N, m)`` or ``(N, S, m)``: unknowns to start from (a warm start); default
    :func:`linear_start`. Newton steps (full, backtracked when they do not reduce the residual)
    until the dimensionless residual is below ``tolerance``. The solution keeps, per row, the
    tangent ``dy/dd`` ``(m, n)`` of the last Jacobian (NaN where none was needed): a predictor
    for warm starts at nearby commands.

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> sol = solve_rod(CosseratRod().tensors(), np.array([[0.0, 2.0, 0.0]]))
    >>> sol.converged.tolist(), sol.tip.round(2).tolist()
    ([True], [[-12.55, -7.25, 108.04]])
    """
    d = np.atleast_2d(np.asarray(d, dtype=float))
    N = len(d)
    m = unknown_count(rod)
    if start is None:
        start = linear_start(rod, d)
    start = np.asarray(start, dtype=float)
    if start.ndim == 2:
        start = start[:, None, :]
    if start.shape[0] != N or start.shape[2] != m:
        raise ValueError(f"start: expected ({N}, S, {m}) unknowns, got shape {start.shape}")
    jac = np.full((N, m, m), np.nan)

    def newton(sub_rod, sub_d, starts, index, jacobian_rod):
        def jacobian(x, rows):
            J = _fd_jacobian(jacobian_rod, x, sub_d[rows], rows)
            # A trial where the integration blew up gives a meaningless difference: its row gets the
            # identity (a step the line search judges like any other) instead of stopping the batch.
            bad = ~np.isfinite(J).all(axis=(1, 2)) | (np.abs(np.nan_to_num(J)).max(axis=(1, 2)) > 1e6)
            J[bad] = np.eye(J.shape[1])
            jac[index[rows]] = J
            return J

        # A rejected trial step can overflow the integration; the line search discards it.
        # A tiny damping keeps a degenerate row (an overflowed trial's Jacobian) from stopping the batch.
        with np.errstate(over="ignore", invalid="ignore"):
            return solve(lambda x, rows: _chunked(sub_rod, x, sub_d[rows], rows, lambda s: s.residual.numpy()), starts,
                         jacobian=jacobian, damping=NEWTON_DAMPING, max_iterations=max_iterations, tolerance=tolerance, tries=8)

    # Inexact Newton: the Jacobian of a coarser grid (a quarter of the steps) costs a quarter of a
    # fine one and differs from it by the discretisation only, so each step still gains several
    # digits; rows it leaves unconverged get the fine Jacobian from where they stopped.
    coarse = coarser(rod)
    result = newton(rod, d, start, np.arange(N), coarse)
    if not result.converged.all() and coarse is not rod:
        again = np.flatnonzero(~result.converged)
        sub = rod.take(again)
        redo = newton(sub, d[again], result.solution[again][:, None, :], again, sub)
        for name in ("solution", "residual", "error", "converged", "iterations"):
            getattr(result, name)[again] = getattr(redo, name)
    rows = np.arange(N)
    final = _chunked(rod, result.solution, d, rows, lambda s: np.concatenate([s.tip.numpy(), s.tension.numpy().T], axis=1))
    n = d.shape[1]
    tangent = np.full((N, m, n), np.nan)
    ok = np.isfinite(jac).all(axis=(1, 2))
    if ok.any():
        dFdd = np.zeros((m, n))
        dFdd[m - n :, :] = -np.eye(n) / rod.length_scale
        Jok = jac[ok]
        fine = np.abs(np.linalg.det(Jok)) > 1e-30  # a degenerate Jacobian gives no tangent
        ok[np.flatnonzero(ok)[~fine]] = False
        tangent[ok] = -np.linalg.solve(Jok[fine], np.broadcast_to(dFdd, (int(fine.sum()), m, n)))
    return RodSolution(result.solution, result.residual, result.converged, result.iterations, final[:, 3:], final[:, :3], tangent)


def patch_rows(sol: RodSolution, redo) -> None:
    """Replace the unconverged rows of ``sol`` by ``redo(rows)`` (a :class:`RodSolution` of those
    rows) where that converged.

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod(tip_force=(1.0, 0.0, 0.0)).tensors()
    >>> d = np.array([[0.0, 2.0, 0.0]])
    >>> sol = solve_rod(rod, d, max_iterations=1)
    >>> sol.converged.tolist()
    [False]
    >>> patch_rows(sol, lambda rows: solve_rod(rod, d[rows]))
    >>> sol.converged.tolist(), sol.tip.round(2).tolist()
    ([True], [[-5.51, -9.2, 108.36]])
    """
    bad = np.flatnonzero(~sol.converged)
    again = redo(bad)
    ok = again.converged
    for name in ("unknowns", "residual", "converged", "iterations", "tension", "tip", "tangent"):
        getattr(sol, name)[bad[ok]] = getattr(again, name)[ok]


def fd_sensitivities(rod: RodTensors, y: np.ndarray, d: np.ndarray) -> np.ndarray:
    """d(tip)/d(commands) ``(N, 3, n)`` like :func:`sensitivities`, from forward differences of
    the shooting map on the coarse grid (a few times cheaper; for search directions).

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> d = np.array([[0.0, 2.0, 0.0]])
    >>> fd_sensitivities(rod, solve_rod(rod, d).unknowns, d).round(0) + 0.0
    array([[[ 0., -6.,  6.],
            [ 7., -4., -4.],
            [ 0., -2.,  0.]]])
    """
    y = np.asarray(y, dtype=float)
    d = np.asarray(d, dtype=float)
    N, m = y.shape
    n = d.shape[1]
    Jy, Jt = _fd_jacobian(coarser(rod), y, d, np.arange(N), with_tip=True)
    dFdd = np.zeros((m, n))
    dFdd[m - n :, :] = -np.eye(n) / rod.length_scale
    return Jt @ -np.linalg.solve(Jy, np.broadcast_to(dFdd, (N, m, n)))


def coarser(rod: RodTensors, factor: int = 4) -> RodTensors:
    """The same rod on a grid ``factor`` times coarser (at least 4 steps per segment; disk routing
    keeps its grid).

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> rod.steps, coarser(rod).steps
    ([16], [4])
    """
    if rod.disks[0] or max(rod.steps) <= 4:
        return rod
    return replace(rod, steps=[max(4, k // factor) for k in rod.steps])


def sensitivities(rod: RodTensors, y: np.ndarray, d: np.ndarray) -> np.ndarray:
    """d(tip)/d(commands) ``(N, 3, n)`` (mm/mm) at converged unknowns ``y`` ``(N, m)`` of commands
    ``d`` ``(N, n)`` mm.

    ``dF/dy`` and ``dtip/dy`` of one shooting pass come from reverse-mode automatic
    differentiation (all ``m + 3`` output rows at once, ``is_grads_batched``); ``dF/dd`` is exact
    (``-1/length_scale`` on each tendon's row); then ``dtip/dd = -dtip/dy (dF/dy)^-1 dF/dd`` (the
    implicit function theorem).

    Examples
    --------
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> d = np.array([[0.0, 2.0, 0.0]])
    >>> J = sensitivities(rod, solve_rod(rod, d).unknowns, d)
    >>> J.round(1) + 0.0
    array([[[ 0. , -6.2,  6.3],
            [ 7.2, -3.6, -3.6],
            [ 0.3, -1.6,  0.3]]])
    """
    y = np.asarray(y, dtype=float)
    d = np.asarray(d, dtype=float)
    N, m = y.shape
    n = d.shape[1]
    out = np.empty((N, 3, n))
    dFdd = np.zeros((m, n))
    dFdd[m - n :, :] = -np.eye(n) / rod.length_scale
    for start in range(0, N, CHUNK // 4):
        sl = slice(start, start + CHUNK // 4)
        part = rod.take(np.arange(N)[sl])
        with torch.enable_grad():
            yt = _t(y[sl]).requires_grad_()
            shot = shoot(part, yt, _t(d[sl]))
            full = torch.cat([shot.residual, shot.tip], dim=1)  # (k, m + 3)
            k = full.shape[1]
            seeds = torch.eye(k, dtype=torch.float64)[:, None, :].expand(k, len(yt), k)
            (grads,) = torch.autograd.grad(full, yt, grad_outputs=seeds, is_grads_batched=True)
        Jall = grads.permute(1, 0, 2).numpy()  # (rows, m + 3, m)
        Jy, Jtip = Jall[:, :m, :], Jall[:, m:, :]
        out[sl] = Jtip @ -np.linalg.solve(Jy, np.broadcast_to(dFdd, (len(Jy), m, n)))
    return out
