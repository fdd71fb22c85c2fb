"""Piecewise constant curvature (PCC): ``m`` segments of ``n`` cables, distal cables routed
through the proximal segments.

Routing
-------
* Segment ``k = 1..m`` (1 at the base) is a constant-curvature arc of rest length ``L_k`` mm.
* Cables are numbered segment by segment: cables ``(k-1) n + 1 .. k n`` belong to segment ``k``;
  they end at its distal disk and run parallel to the backbone through segments ``1..k``, at
  ``r_k`` mm from the axis and at the angle
  ``psi_{k,i} = pi/2 + offset_k + 2 pi (i-1)/n`` about the local z axis of every disk (the disks
  do not twist: each segment's frame is carried torsion-free to the next). The default offsets
  ``offset_k = 2 pi (k-1) / (n m)`` interleave the segments' cables (for 2 x 3 cables: 90, 210,
  330 degrees, then 150, 270, 30 degrees).

Closed forms
------------
Segment ``k`` bends by the vector ``beta_k`` (rad; bending angle ``|beta_k|``, bending plane
``atan2``) and is compressed by ``c_k`` mm (arc length ``s_k = L_k - c_k``). A cable at angle
``psi`` and radius ``rho`` is shortened in segment ``k`` by ``c_k + rho beta_k . e(psi)``, so
cable ``i`` of segment ``j`` is pulled by the sum over the segments it passes through:

    d_{j,i} = C_j + r_j B_j . e(psi_{j,i}),   B_j = beta_1 + ... + beta_j,   C_j = c_1 + ... + c_j.

The cables of segment ``j`` give ``B_j`` and ``C_j`` exactly as a single segment gives its bend
(:class:`~tendonlab.kinematics.ConstantCurvature`; least squares for ``n > 3``):

    B_j = 2/(n r_j) sum_i d_{j,i} e(psi_{j,i}),   C_j = mean_i d_{j,i},
    beta_j = B_j - B_{j-1},   c_j = C_j - C_{j-1}   (B_0 = 0, C_0 = 0):

the coupling is a difference of consecutive segments' readings, linear in the displacements.
With ``u = |beta|/2``, ``f = sinc(u)^2``, ``g = sinc(2u)`` and ``K = [[0,0,bx],[0,0,by],[-bx,-by,0]]``
a segment's end in its base frame is ``p = s (f beta/2, g)`` and its torsion-free rotation
``R = I + g K + (f/2) K^2`` (``R_z(phi) R_y(theta) R_z(-phi)``); the tip is the product of the
segments' transforms. One segment of three cables is :class:`ConstantCurvature` (same tips,
backbone and Jacobian; its ``pose`` differs by the tip twist: ``R_cc = R R_z(phi)``).

Slack
-----
A cable can pull, never push. Segment ``j``'s cables ask of the segment's own arc the local pulls
``a_i = d_{j,i} - (C_{j-1} + r_j B_{j-1} . e(psi_{j,i}))`` (mm; their pull less what the proximal
segments already shorten their path), read as one segment reads its cables:
``beta_j = 2/(n r_j) sum_i a_i e(psi_{j,i})``, ``c_j = mean_i a_i``. A negative ``c_j`` would
stretch the segment beyond its rest length, which only a push can do: there the segment is
**slack**. It keeps its rest length (``c_j = 0``) and bends by the least ``|beta_j|`` for which no
cable's path is longer than the cable, ``r_j beta_j . e(psi_{j,i}) >= a_i`` (the backbone
relaxes towards straight until its cables hold it; with every ``a_i <= 0`` it stays straight).
For three cables that set is a triangle that shrinks to the taut point as ``c_j`` reaches zero,
so the map is continuous; it is piecewise linear in the displacements, and the readings ``B_j``,
``C_j`` of the segments after a slack one start from what it really does. On a segment that is
not slack every cable is taut, as in :class:`ConstantCurvature`, which a single segment on its
rails never leaves (its ``c = mean d >= 0``). A pull below zero (a cable let out past home,
``extrapolate=True``) is a cable let out: taut if the bend lengthens its path that much, slack
otherwise, never a push.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tendonlab.kinematics.base import as_batch
from tendonlab.kinematics.constant_curvature import _sinc, _sinc_slope_over_u, cable_layout
from tendonlab.kinematics.redundancy import least_angle, least_pull, least_taut_pull
from tendonlab.rails import Rails

__all__ = ["PiecewiseConstantCurvature"]

# d K / d beta_x and d K / d beta_y.
_KX = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
_KY = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: A slack segment's candidate bend keeps a cable's path this much (mm) shorter than asked at most.
_SLACK_ROUNDOFF_MM = 1e-9


def _slack_candidates(angles: np.ndarray, radius: float) -> np.ndarray:
    """``(K, 3, n)``: the linear maps from a slack segment's local pulls ``a`` ``(n,)`` mm to the
    candidates ``(beta_x, beta_y, c = 0)`` of its least bend (module docstring): straight, one
    cable taut (``beta = a_i e_i / r``), two taut (``r beta . e_i = a_i``, ``r beta . e_k = a_k``)."""
    n = len(angles)
    e = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (n, 2)
    out = [np.zeros((3, n))]
    for i in range(n):
        W = np.zeros((3, n))
        W[:2, i] = e[i] / radius
        out.append(W)
    for i in range(n):
        for k in range(i + 1, n):
            M = np.stack([e[i], e[k]])
            if abs(np.linalg.det(M)) < 1e-9:  # opposite cables: no single taut bend
                continue
            W = np.zeros((3, n))
            W[:2, [i, k]] = np.linalg.inv(M) / radius
            out.append(W)
    return np.stack(out)


@dataclass(frozen=True)
class _Segments:
    """Per-segment quantities of a batch ``(N, m, ...)``: bend ``beta`` (N, m, 2) rad, arc length
    ``s`` (N, m) mm, ``f``, ``g`` (N, m), local ends ``p`` (N, m, 3) mm, rotations ``R`` (N, m, 3, 3)."""

    beta: np.ndarray
    s: np.ndarray
    u: np.ndarray
    f: np.ndarray
    g: np.ndarray
    p: np.ndarray
    R: np.ndarray


def _skew(beta: np.ndarray) -> np.ndarray:
    """``K`` ``(..., 3, 3)`` of bends ``(..., 2)``: ``[[0,0,bx],[0,0,by],[-bx,-by,0]]``."""
    K = np.zeros(beta.shape[:-1] + (3, 3))
    K[..., 0, 2], K[..., 1, 2] = beta[..., 0], beta[..., 1]
    K[..., 2, 0], K[..., 2, 1] = -beta[..., 0], -beta[..., 1]
    return K


@dataclass(frozen=True)
class PiecewiseConstantCurvature:
    """``len(lengths)`` constant-curvature segments of ``cables_per_segment`` cables each (see the
    module docstring for the routing and the closed forms), batch-first like every model.

    ``lengths``: rest length of each segment, base first (mm); ``cable_radius``: one radius for
    every cable or one per segment (mm); ``segment_offsets``: the cable-angle offset of each
    segment (rad), default interleaved; ``max_displacement``: the rail of every cable (mm);
    ``tendons_push``: read every segment as taut, a stretched one too (the linear map; as
    the Cosserat rod's flag of that name), instead of letting its cables go slack. Commands are ``(N, m n)`` mm, segment 1's cables first.

    Examples
    --------
    >>> model = PiecewiseConstantCurvature()          # two segments of 55 mm, 3 cables each
    >>> model.forward([0, 0, 0, 0, 0, 0]).round(6).tolist()
    [0.0, 0.0, 110.0]
    """

    lengths: tuple = (55.0, 55.0)
    cables_per_segment: int = 3
    cable_radius: float | tuple = 5.0
    max_displacement: float = 10.0
    segment_offsets: tuple | None = None
    tendons_push: bool = False
    rails: Rails = field(init=False, repr=False, compare=False)
    _angles: np.ndarray = field(init=False, repr=False, compare=False)
    _read: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lengths = tuple(float(v) for v in np.atleast_1d(self.lengths))
        m, n = len(lengths), self.cables_per_segment
        if m < 1 or not all(np.isfinite(v) and v > 0 for v in lengths):
            raise ValueError(f"lengths must be one or more positive mm, got {self.lengths}")
        if int(n) != n or n < 3:
            raise ValueError(f"cables_per_segment must be an integer >= 3, got {n}")
        radii = tuple(float(v) for v in np.broadcast_to(np.asarray(self.cable_radius, dtype=float), (m,)))
        if not all(np.isfinite(v) and v > 0 for v in radii):
            raise ValueError(f"cable_radius must be positive mm (one, or one per segment), got {self.cable_radius}")
        offsets = self.segment_offsets
        offsets = tuple(2 * np.pi * k / (n * m) for k in range(m)) if offsets is None else tuple(float(v) for v in offsets)
        if len(offsets) != m or not np.isfinite(offsets).all():
            raise ValueError(f"segment_offsets must be {m} finite angles (rad), one per segment, got {self.segment_offsets}")
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "cable_radius", radii if len(set(radii)) > 1 else radii[0])
        object.__setattr__(self, "segment_offsets", offsets)
        object.__setattr__(self, "rails", Rails(m * n, self.max_displacement))
        angles = np.stack([cable_layout(n, off) for off in offsets])  # (m, n)
        object.__setattr__(self, "_angles", angles)
        # Per segment: the cable directions (n, 2), the taut reading (3, n) of the local pulls, the
        # slack candidates (K, 3, n) and the fallback of a slack segment with no candidate (n > 3).
        read = []
        for j in range(m):
            e = np.stack([np.cos(angles[j]), np.sin(angles[j])], axis=1)
            taut = np.vstack([2.0 / (n * radii[j]) * e.T, np.full((1, n), 1.0 / n)])
            fallback = taut.copy()
            fallback[2] = 0.0
            read.append((e, radii[j], taut, _slack_candidates(angles[j], radii[j]), fallback))
        object.__setattr__(self, "_read", tuple(read))

    # ----------------------------------------------------------------------- description
    @property
    def segments(self) -> int:
        """Number of segments ``m``."""
        return len(self.lengths)

    @property
    def n_cables(self) -> int:
        """Number of cables ``m n``."""
        return self.rails.n_cables

    @property
    def cable_angles(self) -> np.ndarray:
        """``(m n,)`` rad: each cable's angle about the local z axis, cable 1 first."""
        return self._angles.reshape(-1)

    @property
    def cable_radii(self) -> np.ndarray:
        """``(m n,)`` mm: each cable's distance from the axis."""
        return np.repeat(np.broadcast_to(np.asarray(self.cable_radius, dtype=float), (self.segments,)), self.cables_per_segment)

    def to_dict(self) -> dict:
        """``{"type": "PiecewiseConstantCurvature", **constructor parameters}`` (mm, rad), JSON-ready."""
        radius = self.cable_radius
        return {
            "type": "PiecewiseConstantCurvature",
            "lengths": list(self.lengths),
            "cables_per_segment": int(self.cables_per_segment),
            "cable_radius": list(radius) if isinstance(radius, tuple) else float(radius),
            "max_displacement": float(self.max_displacement),
            "segment_offsets": list(self.segment_offsets),
            "tendons_push": bool(self.tendons_push),
        }

    def segment_parameters(self, d) -> tuple[np.ndarray, np.ndarray]:
        """Bends ``(N, m, 2)`` rad and compressions ``(N, m)`` mm of displacements ``(N, m n)`` mm:
        ``beta_k`` (its norm the bending angle, its direction the bending plane) and ``c_k >= 0``
        (a slack segment keeps its rest length, module docstring).

        Examples
        --------
        >>> beta, c = PiecewiseConstantCurvature().segment_parameters([3.0, 3.0, 3.0, 0.0, 0.0, 0.0])
        >>> c.round(9).tolist(), float(abs(beta).max().round(9))   # segment 2's cables are slack: it stays straight
        ([[3.0, 0.0]], 0.0)
        """
        arr, _ = as_batch(d, self.n_cables, "displacements")
        q = self._parameters(arr)[0]
        return q[..., :2], q[..., 2]

    def slack(self, d) -> np.ndarray:
        """``(N, m n)`` mm: how much longer each cable is than its path in the robot (0: taut) for
        displacements ``(N, m n)`` mm; with three cables a segment, non-zero only on the cables of a
        slack segment.

        Examples
        --------
        >>> PiecewiseConstantCurvature().slack([3.0, 3.0, 3.0, 1.0, 0.0, 0.0]).round(6).tolist()
        [0.0, 0.0, 0.0, 2.0, 3.0, 3.0]
        """
        arr, single = as_batch(d, self.n_cables, "displacements")
        q = self._parameters(arr)[0]
        B, C = np.cumsum(q[..., :2], axis=1), np.cumsum(q[..., 2], axis=1)  # (N, m, 2), (N, m)
        e = np.stack([np.cos(self._angles), np.sin(self._angles)], axis=-1)  # (m, n, 2)
        radii = np.broadcast_to(np.asarray(self.cable_radius, dtype=float), (self.segments,))
        path = C[:, :, None] + radii[None, :, None] * np.einsum("nka,kia->nki", B, e)  # (N, m, n)
        out = np.maximum(path.reshape(len(arr), -1) - arr, 0.0)
        out[out < _SLACK_ROUNDOFF_MM] = 0.0
        return out[0] if single else out

    def _parameters(self, d: np.ndarray, derivative: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """``(beta_x, beta_y, c)`` of every segment ``(N, m, 3)`` of displacements ``(N, m n)`` mm,
        segment by segment from the base (module docstring, slack included), and with
        ``derivative`` their Jacobian ``(N, 3 m, m n)`` (constant on each piece of the map)."""
        N, m, n = len(d), self.segments, self.cables_per_segment
        q = np.empty((N, m, 3))
        B, C = np.zeros((N, 2)), np.zeros(N)
        G = np.zeros((N, 3 * m, m * n)) if derivative else None
        dB, dC = np.zeros((N, 2, m * n)), np.zeros((N, m * n))
        for j, (e, radius, taut, candidates, fallback) in enumerate(self._read):
            cols = slice(j * n, (j + 1) * n)
            a = d[:, cols] - C[:, None] - radius * (B @ e.T)  # (N, n) local pulls
            W = np.broadcast_to(taut, (N, 3, n))
            qj = a @ taut.T
            slack = np.flatnonzero(qj[:, 2] < 0.0) if not self.tendons_push else np.empty(0, dtype=int)
            if slack.size:
                local = a[slack]
                cand = np.einsum("kpn,sn->skp", candidates, local)  # (S, K, 3)
                path = radius * cand[..., :2] @ e.T  # (S, K, n), c = 0
                ok = (path >= local[:, None, :] - _SLACK_ROUNDOFF_MM).all(axis=2)
                size = np.where(ok, (cand[..., :2] ** 2).sum(axis=2), np.inf)
                best = np.argmin(size, axis=1)
                pick = np.where(np.isfinite(size[np.arange(slack.size), best])[:, None, None], candidates[best], fallback)
                W = W.copy()
                W[slack] = pick
                qj[slack] = np.einsum("spn,sn->sp", pick, local)
            q[:, j] = qj
            if derivative:
                # da/dd: the segment's own cables, less what the proximal readings' derivatives move.
                da = -dC[:, None, :] - radius * np.einsum("ia,nab->nib", e, dB)
                da[:, np.arange(n), j * n + np.arange(n)] += 1.0
                G[:, 3 * j : 3 * j + 3] = W @ da
                dB, dC = dB + G[:, 3 * j : 3 * j + 2], dC + G[:, 3 * j + 2]
            B, C = B + qj[:, :2], C + qj[:, 2]
        return q, G

    # ---------------------------------------------------------------------------- forward
    def _commands(self, d, extrapolate: bool, what: str) -> tuple[np.ndarray, bool]:
        """``d`` as ``(N, m n)`` mm and whether it came as one row; off the rails a RailError
        (:meth:`~tendonlab.rails.Rails.check`) unless ``extrapolate``."""
        arr, single = as_batch(d, self.n_cables, "displacements")
        if not extrapolate:
            self.rails.check(arr, what=what)
        return arr, single

    def _segments(self, d: np.ndarray, q: np.ndarray | None = None) -> _Segments:
        q = self._parameters(d)[0] if q is None else q
        beta, c = q[..., :2], q[..., 2]
        s = np.asarray(self.lengths) - c
        theta = np.linalg.norm(beta, axis=-1)
        u = theta / 2.0
        su = _sinc(u)
        f, g = su * su, _sinc(theta)
        p = np.concatenate([(s * f)[..., None] * beta / 2.0, (s * g)[..., None]], axis=-1)
        K = _skew(beta)
        R = np.eye(3) + g[..., None, None] * K + (f / 2.0)[..., None, None] * (K @ K)
        return _Segments(beta, s, u, f, g, p, R)

    @staticmethod
    def _chain(seg: _Segments) -> tuple[np.ndarray, np.ndarray]:
        """Base-frame position ``(N, m+1, 3)`` and rotation ``(N, m+1, 3, 3)`` of every disk."""
        N, m = seg.s.shape
        P = np.zeros((N, m + 1, 3))
        R = np.empty((N, m + 1, 3, 3))
        R[:, 0] = np.eye(3)
        for k in range(m):
            P[:, k + 1] = P[:, k] + np.einsum("nij,nj->ni", R[:, k], seg.p[:, k])
            R[:, k + 1] = R[:, k] @ seg.R[:, k]
        return P, R

    def forward(self, d, *, extrapolate: bool = False) -> np.ndarray:
        """Tip position in the base frame. ``d``: ``(N, m n)`` mm -> ``(N, 3)`` mm. Off the rails a
        :class:`~tendonlab.rails.RailError` unless ``extrapolate`` (a pull below zero lets a cable
        out, module docstring)."""
        arr, single = self._commands(d, extrapolate, "forward kinematics")
        tip = self._chain(self._segments(arr))[0][:, -1]
        return tip[0] if single else tip

    def pose(self, d, *, extrapolate: bool = False) -> np.ndarray:
        """``T_base_tip`` ``(N, 4, 4)`` (translation mm) of ``(N, m n)`` mm, torsion-free frames; its
        third column is the tip's tangent. Off the rails a RailError unless ``extrapolate``."""
        arr, single = self._commands(d, extrapolate, "pose")
        P, R = self._chain(self._segments(arr))
        T = np.zeros((len(arr), 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R[:, -1], P[:, -1], 1.0
        return T[0] if single else T

    def backbone(self, d, points: int = 20, *, extrapolate: bool = False) -> np.ndarray:
        """``points`` points ``(N, points, 3)`` mm at equal fractions of the whole arc length,
        base to tip, for ``(N, m n)`` mm. Off the rails a RailError unless ``extrapolate``."""
        if points < 2:
            raise ValueError(f"points must be >= 2, got {points}")
        arr, single = self._commands(d, extrapolate, "backbone")
        seg = self._segments(arr)
        P, R = self._chain(seg)
        N, m = seg.s.shape
        ends = np.concatenate([np.zeros((N, 1)), np.cumsum(seg.s, axis=1)], axis=1)  # (N, m+1)
        t = ends[:, -1:] * np.linspace(0.0, 1.0, points)[None, :]  # arc length of each point
        k = (t[:, :, None] > ends[:, None, 1:m]).sum(axis=2)  # its segment, (N, points)
        rows = np.arange(N)[:, None]
        s_k = seg.s[rows, k]
        tau = t - ends[rows, k]
        frac = np.divide(tau, s_k, out=np.zeros_like(tau), where=s_k != 0)
        # The arc up to fraction frac of a segment bends by frac * beta over tau mm.
        beta = seg.beta[rows, k] * frac[..., None]
        theta = np.linalg.norm(beta, axis=-1)
        su = _sinc(theta / 2.0)
        local = np.concatenate([(tau * su * su)[..., None] * beta / 2.0, (tau * _sinc(theta))[..., None]], axis=-1)
        out = P[rows, k] + np.einsum("npij,npj->npi", R[rows, k], local)
        return out[0] if single else out

    # ---------------------------------------------------------------------------- jacobian
    def jacobian(self, d, *, extrapolate: bool = False) -> np.ndarray:
        """d(tip)/d(displacements): ``(N, m n)`` mm -> ``(N, 3, m n)`` (mm/mm), analytic.

        With ``w_k`` the tip in the frame of disk ``k`` and ``R_<k`` the rotation of the disk
        before it: ``dtip/dbeta_k = R_<k (dp_k/dbeta_k + dR_k/dbeta_k w_k)``,
        ``dtip/dc_k = -R_<k p_k / s_k``, then ``d(beta, c)/dd`` of the coupling (constant on each
        piece of the map: where a segment is slack, that of its least bend). Off the rails a
        RailError unless ``extrapolate``.
        """
        arr, single = self._commands(d, extrapolate, "jacobian")
        q, G = self._parameters(arr, derivative=True)
        seg = self._segments(arr, q)
        P, Rc = self._chain(seg)
        N, m = seg.s.shape
        theta = 2.0 * seg.u
        su = _sinc(seg.u)
        f_slope = 2.0 * su * _sinc_slope_over_u(seg.u)  # f'(u)/u
        g_slope = _sinc_slope_over_u(theta)  # g'(theta)/theta
        h, h_slope = seg.f / 2.0, f_slope / 8.0  # (1 - cos theta)/theta^2 and its slope over theta
        K = _skew(seg.beta)
        KK = K @ K
        b = seg.beta
        dq = np.empty((N, 3, m, 3))  # dtip / d(beta_x, beta_y, c) of each segment
        for k in range(m):
            w = np.einsum("nji,nj->ni", Rc[:, k + 1], P[:, -1] - P[:, k + 1])  # tip in disk k+1's frame
            for a, Ka in enumerate((_KX, _KY)):
                ba = b[:, k, a]
                dp = np.empty((N, 3))
                dp[:, :2] = seg.s[:, k, None] * ((f_slope[:, k] * ba / 8.0)[:, None] * b[:, k] + (seg.f[:, k] / 2.0)[:, None] * np.eye(2)[a])
                dp[:, 2] = seg.s[:, k] * g_slope[:, k] * ba
                dR = ((g_slope[:, k] * ba)[:, None, None] * K[:, k] + seg.g[:, k, None, None] * Ka
                      + (h_slope[:, k] * ba)[:, None, None] * KK[:, k] + h[:, k, None, None] * (Ka @ K[:, k] + K[:, k] @ Ka))
                dq[:, :, k, a] = np.einsum("nij,nj->ni", Rc[:, k], dp + np.einsum("nij,nj->ni", dR, w))
            dq[:, :, k, 2] = -np.einsum("nij,nj->ni", Rc[:, k], seg.p[:, k]) / seg.s[:, k, None]
        J = dq.reshape(N, 3, 3 * m) @ G
        return J[0] if single else J

    # ----------------------------------------------------------------------------- inverse
    def canonical(self, d) -> np.ndarray:
        """The same bends with the smallest displacement at zero: ``(N, m n)`` mm -> ``(N, m n)`` mm.

        An equal pull on every cable compresses segment 1 only (``c_1``); every bend stays.
        """
        arr, single = as_batch(d, self.n_cables, "displacements")
        out = arr - arr.min(axis=1, keepdims=True)
        return out[0] if single else out

    def inverse(self, p, *, tol: float = 1e-3, on_miss: str = "raise", direction=None, taut: float | None = None) -> np.ndarray:
        """The commands whose tip is ``p`` with the least total pull (``sum d``), or with
        ``direction`` (a unit vector ``(3,)`` or ``(N, 3)``, base frame) the tip tangent closest in
        angle to it, or with ``taut`` (a margin, mm) the least total pull among the commands that
        keep every cable taut, each segment compressed by at least that margin
        (:func:`~tendonlab.kinematics.redundancy.least_taut_pull`): ``(N, 3)`` mm -> ``(N, m n)`` mm.

        With more than three cables a tip leaves the command redundant; the secondary objective
        that resolves it is the least total pull (:func:`~tendonlab.kinematics.redundancy.least_pull`)
        or the least angle (:func:`~tendonlab.kinematics.redundancy.least_angle`, which also reports
        the angle reached). A tip farther than ``tol`` mm from every command's tip raises
        :class:`~tendonlab.kinematics.WorkspaceError` naming the row (``on_miss="raise"``) or gets
        the commands of its nearest reachable point (``on_miss="project"``).

        Examples
        --------
        >>> model = PiecewiseConstantCurvature()
        >>> d = model.inverse([0.0, 0.0, 100.0], direction=[0.0, 0.0, 1.0])   # straight up, 100 mm high
        >>> (model.forward(d).round(6) + 0.0).tolist(), (model.pose(d)[:3, 2].round(6) + 0.0).tolist()
        ([0.0, 0.0, 100.0], [0.0, 0.0, 1.0])
        """
        pts, single = as_batch(p, 3, "tip positions")
        if direction is not None and taut is not None:
            raise ValueError(f"direction {direction} and taut {taut}: give one secondary objective, not both")
        if taut is not None:
            d = least_taut_pull(self, pts, margin=taut, tol=tol, on_miss=on_miss).solution
        elif direction is None:
            d = least_pull(self, pts, tol=tol, on_miss=on_miss).solution
        else:
            d = least_angle(self, pts, direction, tol=tol, on_miss=on_miss).solution
        return d[0] if single else d
