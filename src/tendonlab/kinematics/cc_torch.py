"""The constant-curvature model on torch tensors: the formulas of
:mod:`~tendonlab.kinematics.constant_curvature`, differentiable, on the tensor's device and dtype.

:class:`~tendonlab.kinematics.ConstantCurvature`'s ``forward``, ``pose`` and ``jacobian`` call
these when given a ``torch.Tensor``, so a loss on predicted tips can be backpropagated to the
displacements (or to a network that produced them). torch is imported only by a caller that
already has a tensor: this module imports nothing of torch at import time.

Every function of the bend is written in ``u^2`` (the square of the half bending angle), with the
series of ``sin(u)/u``, ``cos(u)`` and ``(u cos u - sin u)/u^3`` below a small ``u``, so the
gradients are finite at the straight pose too (``torch.where`` with a safe operand in the branch
not taken). In float64 the values equal the numpy path's to about 1e-12 mm. Example::

    import torch
    from tendonlab import ConstantCurvature

    d = torch.tensor([[2.0, 0.0, 1.0]], dtype=torch.float64, requires_grad=True)
    tip = ConstantCurvature().forward(d)          # (1, 3) tensor, mm
    tip[0, 0].backward()                          # d.grad: d(x)/d(d), mm/mm
"""

from __future__ import annotations

import sys

__all__ = ["forward", "is_tensor", "jacobian", "pose"]

#: Below this ``u^2`` (u = 1e-4 rad) the series of sin(u)/u and cos(u) are used (error < 1e-24).
_SMALL_U2 = 1e-8
#: Below this ``u^2`` (u = 1e-2 rad) the series of (u cos u - sin u)/u^3 is used, as in numpy.
_SMALL_U2_DERIV = 1e-4


def is_tensor(x) -> bool:
    """Whether ``x`` is a ``torch.Tensor``, without importing torch (a tensor implies it is loaded).

    Examples
    --------
    >>> is_tensor(np.zeros(3))
    False
    """
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def _batch(model, d):
    """``(N, n)`` view of ``d`` and whether it was one ``(n,)`` command; ValueError for a bad shape."""
    if d.ndim == 1 and d.shape[0] == model.n_cables:
        return d[None, :], True
    if d.ndim == 2 and d.shape[1] == model.n_cables:
        return d, False
    raise ValueError(f"displacements: expected shape ({model.n_cables},) or (N, {model.n_cables}), got {tuple(d.shape)}")


def _constants(model, d):
    import torch

    dirs = torch.as_tensor(model._cable_dirs, dtype=d.dtype, device=d.device)
    return torch, dirs, 1.0 / (model.n_cables * model.cable_radius)


def _bend(model, d):
    """Bending vector ``b`` (N, 2), ``u^2`` (N,), the arc length ``s`` (N,), sinc(u), cos(u)."""
    torch, dirs, c = _constants(model, d)
    b = d @ dirs
    u2 = (b * b).sum(dim=1) * (c * c)
    small = u2 < _SMALL_U2
    u = torch.sqrt(torch.where(small, torch.ones_like(u2), u2))
    sinc = torch.where(small, 1.0 - u2 / 6.0 + u2 * u2 / 120.0, torch.sin(u) / u)
    cos = torch.where(small, 1.0 - u2 / 2.0 + u2 * u2 / 24.0, torch.cos(u))
    s = model.length - d.mean(dim=1)
    return b, u2, s, sinc, cos


def forward(model, d):
    """Tips ``(N, 3)`` mm (a tensor, differentiable) of displacements ``d`` ``(N, n)`` or ``(n,)`` mm.

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> tip = forward(ConstantCurvature(), torch.tensor([[0.0, 2.0, 0.0]], dtype=torch.float64))
    >>> tip.shape, np.allclose(tip.numpy(), ConstantCurvature().forward([[0.0, 2.0, 0.0]]))
    (torch.Size([1, 3]), True)
    """
    arr, single = _batch(model, d)
    torch, _, c = _constants(model, arr)
    b, _, s, sinc, cos = _bend(model, arr)
    planar = s * sinc * sinc * c
    tip = torch.stack([planar * b[:, 0], planar * b[:, 1], s * sinc * cos], dim=1)
    return tip[0] if single else tip


def _sinc_slope_over_u(torch, u2):
    """(d/du sinc(u)) / u as a function of ``u^2``, finite (-1/3) at 0."""
    small = u2 < _SMALL_U2_DERIV
    safe = torch.where(small, torch.ones_like(u2), u2)
    u = torch.sqrt(safe)
    direct = (u * torch.cos(u) - torch.sin(u)) / (safe * u)
    series = -1.0 / 3.0 + u2 / 30.0 - u2 * u2 / 840.0
    return torch.where(small, series, direct)


def jacobian(model, d):
    """d(tip)/d(displacements) ``(N, 3, n)`` (mm/mm, a tensor, differentiable) of ``d`` ``(N, n)``
    mm; the analytic form of :meth:`ConstantCurvature.jacobian`.

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> J = jacobian(ConstantCurvature(), torch.tensor([[0.0, 2.0, 0.0]], dtype=torch.float64))
    >>> J.shape, np.allclose(J.numpy(), ConstantCurvature().jacobian([[0.0, 2.0, 0.0]]))
    (torch.Size([1, 3, 3]), True)
    """
    arr, single = _batch(model, d)
    torch, dirs, c = _constants(model, arr)
    n = model.n_cables
    b, u2, s, sinc, _ = _bend(model, arr)
    f = sinc * sinc
    f_slope = 2.0 * sinc * _sinc_slope_over_u(torch, u2)  # f'(u) / u
    g_slope = 4.0 * _sinc_slope_over_u(torch, 4.0 * u2)  # g'(u) / u with g(u) = sinc(2u)
    tip = forward(model, arr)
    be = b @ dirs.T  # (N, n): b . e_j
    s3 = s[:, None, None]
    J_xy = (
        -tip[:, :2, None] / (n * s3)
        + s3 * c**3 * f_slope[:, None, None] * b[:, :, None] * be[:, None, :]
        + (s * c * f)[:, None, None] * dirs.T[None, :, :]
    )
    J_z = -tip[:, 2:3] / (n * s[:, None]) + (s * c * c * g_slope)[:, None] * be
    J = torch.cat([J_xy, J_z[:, None, :]], dim=1)
    return J[0] if single else J


def pose(model, d):
    """``T_base_tip`` ``(N, 4, 4)`` (a tensor; translation mm) of displacements ``(N, n)`` mm, as
    :meth:`ConstantCurvature.pose`: the bending plane's angle is 0 at the straight pose.

    Examples
    --------
    >>> import torch
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> T = pose(ConstantCurvature(), torch.zeros((1, 3), dtype=torch.float64))
    >>> T.shape, T[0, :3, 3].tolist()
    (torch.Size([1, 4, 4]), [0.0, 0.0, 110.0])
    """
    arr, single = _batch(model, d)
    torch, _, c = _constants(model, arr)
    b, _, _, sinc, cos = _bend(model, arr)
    norm2 = (b * b).sum(dim=1)
    straight = norm2 == 0
    norm = torch.sqrt(torch.where(straight, torch.ones_like(norm2), norm2))
    cp = torch.where(straight, torch.ones_like(norm2), b[:, 0] / norm)
    sp = torch.where(straight, torch.zeros_like(norm2), b[:, 1] / norm)
    ct = 2.0 * cos * cos - 1.0  # cos(theta), theta = 2u
    st_over_b = 2.0 * sinc * cos * c  # sin(theta) / |b|
    zero = torch.zeros_like(ct)
    tip = forward(model, arr)
    rows = [
        torch.stack([cp * ct, -sp, b[:, 0] * st_over_b, tip[:, 0]], dim=1),
        torch.stack([sp * ct, cp, b[:, 1] * st_over_b, tip[:, 1]], dim=1),
        torch.stack([-norm * st_over_b * (~straight), zero, ct, tip[:, 2]], dim=1),
        torch.stack([zero, zero, zero, torch.ones_like(ct)], dim=1),
    ]
    T = torch.stack(rows, dim=1)
    return T[0] if single else T

