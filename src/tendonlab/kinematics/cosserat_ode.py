"""Batched shooting of a tendon-driven Cosserat rod in torch float64 (the numerics behind
:class:`~tendonlab.kinematics.cosserat.CosseratRod`).

The rod (Rucker & Webster 2011, "Statics and dynamics of continuum robots with general tendon
routing and external loading") has state ``p`` (position, mm), ``R`` (orientation), ``v`` and
``u`` (linear and angular strain in the body frame, 1 and 1/mm) along the reference arc length
``s`` (mm). The rod's internal force and moment are ``n = R K_se (v - e3)``,
``m = R K_bt u`` with ``K_se = diag(GA, GA, EA)`` (N) and ``K_bt = diag(EI, EI, GJ)`` (N mm^2).

Tendon ``i`` runs parallel to the backbone at the body-frame offset ``r_i = (x_i, y_i, 0)`` mm
and carries the tension ``tau_i`` (N) up to its termination at the end of its segment.

* **fully constrained** routing: the tendon is held along the backbone everywhere. With
  ``w_i = v + u x r_i`` and ``A_i = tau_i (I - w_i w_i^T / |w_i|^2) / |w_i|``, the strains obey
  the 6 x 6 system of Rucker & Webster (eq. 17) ``[[K_se + A, G], [B, K_bt + H]] [v'; u'] = [d; c]``
  (symmetric positive definite for ``tau >= 0``), solved here per point by an unrolled
  LDL^T factorisation.
* **disk-constrained** routing: the tendon is held only at spacer disks; between two disks it is
  a straight chord and the rod is free of tendon loads (its ODE has no linear system). Each
  sub-segment starts with unknown strains (multiple shooting); the residual holds the force and
  moment balance of every disk under the tendon forces ``tau_i (t_next - t_prev)``.

Loads: distributed self-weight ``weight * gravity`` (N/mm, base frame) and a point force and
moment at the tip (N, N mm, base frame). A tendon's length in the rod is ``int |w_i| ds`` (or
the sum of its chords); displacement control asks ``L_i - length_i + c_i tau_i = d_i - slack_i``
(``c_i`` the tendon compliance, mm/N). A tendon that cannot push has ``tau_i = F max(z_i, 0)``
and the residual ``... + k_i min(z_i, 0)`` (semismooth complementarity: ``z_i < 0`` is slack).

Integration is classical RK4 on a fixed grid (``steps`` per segment), every quantity a torch
tensor whose last axis is the batch ``B`` (vectors ``(3, B)``, per-tendon vectors ``(3, n, B)``),
so one pass solves many configurations at once with few, large tensor operations; parameters
may be shared (last axis 1, or a scalar) or per configuration (last axis ``B``), which the
calibration uses for its parameter derivatives.
"""

from __future__ import annotations

import torch

from tendonlab.kinematics.cosserat_tensors import RodTensors, Shot

__all__ = ["cross", "ldl_solve", "shoot_fully"]

#: Rows of the state ``(S, B)``: position, orientation (row-major), strains, tendon lengths.
_P, _R, _V, _U, _ELL = slice(0, 3), slice(3, 12), slice(12, 15), slice(15, 18), 18


# ------------------------------------------------------------------------------ helpers
def cross(a, b, dim: int = 0):
    """Cross product along ``dim`` (size 3) of broadcasting tensors (written out: for small
    leading axes it is several times faster than ``torch.linalg.cross``).

    Examples
    --------
    >>> import torch
    >>> a = torch.tensor([[1.0], [0.0], [0.0]], dtype=torch.float64)
    >>> b = torch.tensor([[0.0], [1.0], [0.0]], dtype=torch.float64)
    >>> cross(a, b).ravel().tolist()
    [0.0, 0.0, 1.0]
    """
    a0, a1, a2 = a.unbind(dim)
    b0, b1, b2 = b.unbind(dim)
    return torch.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], dim=dim)


_E3 = torch.tensor([[0.0], [0.0], [1.0]], dtype=torch.float64)


def _p_map() -> torch.Tensor:
    """``(36, 6)``: the entries of ``sum_i s_i C_i^T C_i`` (``C_i = [I, -skew(r_i)]``) from the sums
    ``S = sum_i s_i (1, x_i, y_i, x_i^2, y_i^2, x_i y_i)``."""
    P = torch.zeros(6, 6, 6, dtype=torch.float64)
    for i in range(3):
        P[i, i, 0] = 1.0
    for (i, j), (k, sign) in {(3, 2): (2, 1.0), (4, 2): (1, -1.0), (5, 0): (2, -1.0), (5, 1): (1, 1.0), (4, 3): (5, -1.0)}.items():
        P[i, j, k] = P[j, i, k] = sign
    P[3, 3, 4] = 1.0
    P[4, 4, 3] = 1.0
    P[5, 5, 3] = P[5, 5, 4] = 1.0
    return P.reshape(36, 6)


_PMAP = _p_map()


def ldl_solve(M: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Solve ``M x = b`` for symmetric positive definite ``M`` ``(k, k, B)``, ``b`` ``(k, B)``:
    right-looking LDL^T, vectorised over the batch.

    Examples
    --------
    >>> import torch
    >>> M = torch.tensor([[4.0, 2.0], [2.0, 3.0]], dtype=torch.float64)[:, :, None]
    >>> b = torch.tensor([[2.0], [1.0]], dtype=torch.float64)
    >>> ldl_solve(M, b).ravel().tolist()
    [0.5, 0.0]
    """
    k = M.shape[0]
    cols, D = [], []
    A = M
    for j in range(k):
        D.append(A[0, 0])
        if j < k - 1:
            a = A[1:, 0]
            col = a / A[0, 0]
            cols.append(col)
            A = A[1:, 1:] - col[:, None] * a[None, :]
    z, rest = [], b
    for j in range(k):
        z.append(rest[0])
        if j < k - 1:
            rest = rest[1:] - cols[j] * rest[0]
    x = [None] * k
    x[k - 1] = z[k - 1] / D[k - 1]
    for j in range(k - 2, -1, -1):
        x[j] = z[j] / D[j] - (cols[j] * torch.stack(x[j + 1 :])).sum(0)
    return torch.stack(x)


def _tendon_dirs(v, u, r):
    """``w_i = v + u x r_i`` ``(3, n, B)``, ``|w_i|`` and ``1/|w_i|`` ``(n, B)``, unit ``w_i/|w_i|``."""
    w = v[:, None] + cross(u[:, None], r)
    nw = torch.sqrt((w * w).sum(0))
    iw = 1.0 / nw
    return w, nw, w * iw, iw


def _tsum(x: torch.Tensor, axis: int = 1) -> torch.Tensor:
    """Sum over the (short) tendon axis as explicit adds: several times faster than a strided
    reduction over a middle axis of a long batch."""
    parts = x.unbind(axis)
    out = parts[0]
    for p in parts[1:]:
        out = out + p
    return out


def _rhs(Y, kse, kbt, fe, tau, r, act, n, W, K):
    """d(state)/ds ``(S, B)`` of the rod in one segment; ``act``: the rows of the active tendons."""
    B = Y.shape[1]
    R = Y[3:12].reshape(3, 3, B)
    v, u = Y[12:15], Y[15:18]
    nb = kse * (v - _E3)
    mb = kbt * u
    fb = (R * fe[:, None]).sum(0)  # R^T f
    c = -cross(u, mb) - cross(v, nb)
    d = -cross(u, nb) - fb
    if tau is not None:
        w, nw, h, iw = _tendon_dirs(v, u, r)
        s = tau * iw
        a_i = s * cross(u[:, None], w)
        d = d - _tsum(a_i)
        c = c - _tsum(cross(r, a_i))
        q = torch.cat([h, cross(r, h)])  # (6, na, B): the tendons' lines
        sq = s * q
        Q = sq[:, None, 0] * q[None, :, 0]  # sum_i s_i q_i q_i^T, (6, 6, B)
        for i in range(1, q.shape[1]):
            Q = Q + sq[:, None, i] * q[None, :, i]
        # sum_i s_i C_i^T C_i from S = sum_i s_i (1, x_i, y_i, x_i^2, y_i^2, x_i y_i), plus the stiffness.
        S = W @ s if W.ndim == 2 else _tsum(W * s)
        M = (torch.addmm(K, _PMAP, S) if K.shape[1] == 1 else _PMAP @ S + K).reshape(6, 6, B) - Q
        x = ldl_solve(M, torch.cat([d, c]))
        dl = torch.zeros((n, B), dtype=Y.dtype).index_copy(0, act, nw)
    else:
        x = torch.cat([d / kse, c / kbt])
        dl = torch.zeros((n, B), dtype=Y.dtype)
    dp = _tsum(R * v[None])
    dR = cross(R, u[None], dim=1)  # R skew(u): row i is (row i of R) x u
    return torch.cat([dp, dR.reshape(9, B), x, dl])


def _integrate(Y, seg, rod, tau, steps, h, record):
    """RK4 over one (sub-)segment from state ``Y`` ``(S, B)``; appends grid states to ``record``."""
    act = rod._index[seg] if not rod.disks[seg] else None
    if act is not None and len(act):
        tau_a, r = tau[act], rod.r[:, act]
    else:
        act, tau_a, r = None, None, None
    fe = rod.weight[seg] * rod.gravity
    W = K = None
    if r is not None:
        x, y = r[0], r[1]
        W = torch.stack(torch.broadcast_tensors(torch.ones_like(x), x, y, x * x, y * y, x * y))  # (6, na, 1 | B)
        if W.shape[-1] == 1:
            W = W[..., 0]  # shared offsets: S = W @ s is one matrix product
        k6 = torch.cat([rod.kse[seg], rod.kbt[seg]]).reshape(6, -1)
        K = torch.zeros((36, k6.shape[1]), dtype=k6.dtype).index_copy(0, torch.arange(0, 36, 7), k6)  # diagonal, (36, 1 | B)
    args = (rod.kse[seg], rod.kbt[seg], fe, tau_a, r, act, rod.n_tendons, W, K)
    half = h / 2.0
    for _ in range(steps):
        k1 = _rhs(Y, *args)
        k2 = _rhs(Y + half * k1, *args)
        k3 = _rhs(Y + half * k2, *args)
        k4 = _rhs(Y + h * k3, *args)
        Y = Y + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        if record is not None:
            record.append(Y)
    return Y


def strain_from_wrench(nb, mb, kse, kbt):
    """Strains ``(v, u)`` ``(3, B)`` of a body-frame internal force ``nb`` and moment ``mb``.

    Examples
    --------
    >>> import torch
    >>> kse = torch.tensor([[100.0], [100.0], [1000.0]], dtype=torch.float64)
    >>> kbt = torch.tensor([[5e4], [5e4], [2e4]], dtype=torch.float64)
    >>> nb = torch.tensor([[0.0], [0.0], [-10.0]], dtype=torch.float64)
    >>> mb = torch.tensor([[50.0], [0.0], [0.0]], dtype=torch.float64)
    >>> v, u = strain_from_wrench(nb, mb, kse, kbt)
    >>> v.ravel().tolist(), u.ravel().tolist()
    ([0.0, 0.0, 0.99], [0.001, 0.0, 0.0])
    """
    return nb / kse + _E3, mb / kbt


def wrench_from_strain(v, u, kse, kbt):
    """Body-frame internal force and moment ``(3, B)`` of strains ``v``, ``u``.

    Examples
    --------
    >>> import torch
    >>> kse = torch.tensor([[100.0], [100.0], [1000.0]], dtype=torch.float64)
    >>> kbt = torch.tensor([[5e4], [5e4], [2e4]], dtype=torch.float64)
    >>> v = torch.tensor([[0.0], [0.0], [0.99]], dtype=torch.float64)
    >>> u = torch.tensor([[0.001], [0.0], [0.0]], dtype=torch.float64)
    >>> nb, mb = wrench_from_strain(v, u, kse, kbt)
    >>> nb.ravel().round(decimals=6).tolist(), mb.ravel().tolist()
    ([0.0, 0.0, -10.0], [50.0, 0.0, 0.0])
    """
    return kse * (v - _E3), kbt * u


def tensions(rod: RodTensors, z):
    """Tensions ``(n, B)`` N from the tendon unknowns ``z`` ``(n, B)``.

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> z = torch.tensor([[0.5], [-0.2], [0.0]], dtype=torch.float64)
    >>> (tensions(rod, z) / rod.force_scale).ravel().tolist()
    [0.5, 0.0, 0.0]
    """
    F = rod.force_scale
    return F * z if rod.can_push else F * torch.clamp(z, min=0.0)


def length_residual(rod: RodTensors, z, tau, ell, d):
    """Residual rows ``(n, B)`` of displacement control (see the module docstring).

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> rod = CosseratRod().tensors()
    >>> zero = torch.zeros((3, 1), dtype=torch.float64)
    >>> ell = torch.full((3, 1), 110.0, dtype=torch.float64)
    >>> length_residual(rod, zero, zero, ell, zero).ravel().tolist()
    [0.0, 0.0, 0.0]
    """
    path = torch.stack([torch.broadcast_to(torch.as_tensor(rod.path_length(i), dtype=z.dtype), z.shape[1:]) for i in range(rod.n_tendons)])
    e = path - ell + rod.compliance * tau - (d - rod.slack)
    if not rod.can_push:
        e = e + rod.force_scale * rod.compliance_gain * torch.clamp(z, max=0.0)
    return e / rod.length_scale


def start_state(p, R, v, u, n, B):
    """State ``(S, B)`` from position ``(3, B)``, rotation ``(9, B)``, strains; tendon lengths 0.

    Examples
    --------
    >>> import torch
    >>> p = torch.zeros((3, 1), dtype=torch.float64)
    >>> R = torch.eye(3, dtype=torch.float64).reshape(9, 1)
    >>> v = torch.tensor([[0.0], [0.0], [1.0]], dtype=torch.float64)
    >>> tuple(start_state(p, R, v, torch.zeros((3, 1), dtype=torch.float64), 3, 2).shape)
    (21, 2)
    """
    parts = [torch.broadcast_to(t, (t.shape[0], B)) for t in (p, R, v, u)]
    return torch.cat(parts + [torch.zeros((n, B), dtype=torch.float64)])


def rot_t(R, x):
    """``R^T x`` for ``R`` ``(9, B)`` row-major and ``x`` ``(3, ...)``.

    Examples
    --------
    >>> import torch
    >>> Rz = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64).reshape(9, 1)
    >>> rot_t(Rz, torch.tensor([[1.0], [0.0], [0.0]], dtype=torch.float64)).ravel().tolist()
    [0.0, -1.0, 0.0]
    """
    return (R.reshape(3, 3, -1) * x[:, None]).sum(0)


def rot(R, x):
    """``R x`` for ``R`` ``(9, B)`` row-major and ``x`` ``(3, ...)``: ``(3, ...)``.

    Examples
    --------
    >>> import torch
    >>> Rz = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64).reshape(9, 1)
    >>> rot(Rz, torch.tensor([[1.0], [0.0], [0.0]], dtype=torch.float64)).ravel().tolist()
    [0.0, 1.0, 0.0]
    """
    Rm = R.reshape(3, 3, -1)
    if x.ndim == 3:  # (3, n, B) per-tendon vectors
        return (Rm[:, :, None] * x[None]).sum(1)
    return (Rm * x[None]).sum(1)


_EYE9 = torch.eye(3, dtype=torch.float64).reshape(9, 1)


def _terminations(Y, k, rod, tau):
    """Body-frame rod wrench just beyond the end of segment ``k``: the wrench at its end plus the
    pull of the tendons ending there."""
    v, u = Y[12:15], Y[15:18]
    nb, mb = wrench_from_strain(v, u, rod.kse[k], rod.kbt[k])
    ending = [i for i, e in enumerate(rod.ends) if e == k]
    if ending:
        r = rod.r[:, ending]
        _, _, h, _ = _tendon_dirs(v, u, r)
        t = tau[ending]
        nb = nb + (t * h).sum(1)
        mb = mb + (t * cross(r, h)).sum(1)
    return nb, mb


def shoot_fully(rod: RodTensors, y: torch.Tensor, d: torch.Tensor, *, record: bool = False) -> Shot:
    """One shooting pass of fully constrained routing: unknowns ``y`` ``(B, m)``, displacements
    ``d`` ``(B, n)`` mm.

    ``y = [n(0)/F, m(0)/M, z]``: the rod's internal force and moment at the base (base frame)
    and the tendon unknowns; ``F, M`` are ``rod.force_scale`` and ``rod.moment_scale``. Returns a
    :class:`Shot`; ``record`` keeps the grid points for the backbone.

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics.cosserat import CosseratRod
    >>> from tendonlab.kinematics.cosserat_solve import linear_start
    >>> rod = CosseratRod().tensors()
    >>> d = np.zeros((1, 3))
    >>> shot = shoot_fully(rod, torch.as_tensor(linear_start(rod, d)), torch.as_tensor(d))
    >>> float(shot.residual.abs().max()) < 1e-9, shot.tip.numpy().round(3).tolist()
    (True, [[0.0, 0.0, 110.0]])
    """
    yt, dt = y.T, d.T
    B = y.shape[0]
    n = rod.n_tendons
    z = yt[6:]
    tau = tensions(rod, z)
    v, u = strain_from_wrench(rod.force_scale * yt[0:3], rod.moment_scale * yt[3:6], rod.kse[0], rod.kbt[0])
    zero = torch.zeros((3, 1), dtype=torch.float64)
    Y = start_state(zero, _EYE9, v, u, n, B)
    rec = [Y] if record else None
    arcs = [0.0] if record else None
    s0 = 0.0
    for k in range(rod.n_segments):
        h = rod.lengths[k] / rod.steps[k]
        Y = _integrate(Y, k, rod, tau, rod.steps[k], h, rec)
        if record:
            arcs += [s0 + h * (j + 1) for j in range(rod.steps[k])]
        s0 = s0 + rod.lengths[k]
        nb, mb = _terminations(Y, k, rod, tau)
        if k + 1 < rod.n_segments:
            v, u = strain_from_wrench(nb, mb, rod.kse[k + 1], rod.kbt[k + 1])
            Y = torch.cat([Y[:12], torch.broadcast_to(v, (3, B)), torch.broadcast_to(u, (3, B)), Y[_ELL:]])
    Rf = Y[_R]
    res_f = (nb - rot_t(Rf, rod.tip_force)) / rod.force_scale
    res_m = (mb - rot_t(Rf, rod.tip_moment)) / rod.moment_scale
    res_l = length_residual(rod, z, tau, Y[_ELL:], dt)
    residual = torch.cat([torch.broadcast_to(res_f, (3, B)), torch.broadcast_to(res_m, (3, B)), res_l]).T
    tip = (Y[_P] + rot(Rf, rod.marker)).T
    shot = Shot(residual, tip, Rf.T.reshape(B, 3, 3), tau)
    if record:
        _record(shot, rec, arcs, B)
    return shot


def _record(shot: Shot, rec: list, arcs: list, B: int) -> None:
    """Fill the shot's grid points from the recorded states ``(S, B)`` and their arc lengths."""
    states = torch.stack(rec)  # (K, S, B)
    shot.nodes = states[:, _P].permute(2, 0, 1)
    Rs = states[:, _R].reshape(len(rec), 3, 3, B)
    shot.tangents = torch.einsum("kijb,kjb->bki", Rs, states[:, _V])
    shot.arc = torch.stack([torch.broadcast_to(torch.as_tensor(a, dtype=torch.float64), (B,)) for a in arcs])
