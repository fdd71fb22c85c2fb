"""Constant-curvature kinematics of one tendon-driven segment (thesis eq. 4.1-4.5).

Conventions
-----------
* Base frame: z along the straight robot, the tip of the straight robot at ``(0, 0, length)``.
* Cable ``i`` (1-based, as on the bench) sits at angle
  ``psi_i = pi/2 + cable_angle_offset + 2*pi*(i-1)/n`` about z, ``cable_radius`` mm from the
  axis. For the thesis's three cables (offset 0) that is 90, 210 and 330 degrees, the layout that
  eq. 4.3 encodes (pulling cable 1 alone gives ``phi = pi/2``).
* A displacement ``d_i >= 0`` shortens cable ``i`` by ``d_i`` mm from home (``l_i = L - d_i``).

Why not the textbook form
-------------------------
Eq. 4.4/4.5 take ``sqrt(l1^2 + l2^2 + l3^2 - l1 l2 - l1 l3 - l2 l3)`` of cable *lengths* (~110 mm),
which cancels catastrophically near the straight pose and is not differentiable there. The same
quantity is the norm of the bending vector ``b = sum_i d_i (cos psi_i, sin psi_i)`` of the
*displacements*, exactly, for any n >= 3 equally spaced cables:

    theta = 2 |b| / (n r),   phi = atan2(b_y, b_x),   s = L - mean(d),   kappa = theta / s.

With ``u = theta / 2`` the tip of eq. 4.2 is, with no division by ``kappa`` or ``|b|``,

    (x, y) = s * sinc(u)^2 * b / (n r),    z = s * sinc(u) * cos(u),

where ``sinc(u) = sin(u)/u``: exact, smooth and NaN-free at the straight pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from tendonlab.kinematics import cc_torch
from tendonlab.kinematics.base import WorkspaceError, as_batch
from tendonlab.kinematics.solver import solve
from tendonlab.rails import ROUNDOFF_MM, Rails

#: Below this half bending angle (rad) the series of sin(u)/u is used (error < 1e-17).
_SMALL_U = 1e-4
#: Below this half bending angle the series of (u cos u - sin u)/u^3 is used.
_SMALL_U_DERIV = 1e-2
#: Rows per block in the batched forward kinematics (temporaries of 64 KiB stay in cache).
_FORWARD_BLOCK = 8192


def cable_layout(n_cables: int, offset: float = 0.0) -> np.ndarray:
    """``(n,)`` rad: the angle of each cable about z, cable 1 first (see the module docstring).

    ``psi_i = pi/2 + offset + 2*pi*(i-1)/n``; ``offset = 0``: the thesis layout (below).

    Examples
    --------
    >>> np.degrees(cable_layout(3)).round(1)
    array([ 90., 210., 330.])
    """
    return np.pi / 2 + offset + 2 * np.pi * np.arange(n_cables) / n_cables


def _sinc(u: np.ndarray) -> np.ndarray:
    """sin(u)/u, exact at 0."""
    safe = np.where(u < _SMALL_U, 1.0, u)
    return np.where(u < _SMALL_U, 1.0 - u * u / 6.0, np.sin(safe) / safe)


def _sinc_slope_over_u(u: np.ndarray) -> np.ndarray:
    """(d/du sinc(u)) / u = (u cos u - sin u) / u^3, finite (-1/3) at 0."""
    safe = np.where(u < _SMALL_U_DERIV, 1.0, u)
    direct = (safe * np.cos(safe) - np.sin(safe)) / safe**3
    u2 = u * u
    series = -1.0 / 3.0 + u2 / 30.0 - u2 * u2 / 840.0
    return np.where(u < _SMALL_U_DERIV, series, direct)


@dataclass(frozen=True)
class ArcParameters:
    """Arc parameters of a batch, all ``(N,)``: ``kappa`` curvature (1/mm), ``phi`` bending-plane
    angle (rad, atan2, 0 when straight), ``theta`` bending angle (rad), ``length`` arc length (mm).

    Examples
    --------
    >>> ConstantCurvature().arc_parameters([[0.0, 2.0, 0.0]]).theta.round(4)
    array([0.2667])
    """

    kappa: np.ndarray
    phi: np.ndarray
    theta: np.ndarray
    length: np.ndarray


@dataclass(frozen=True)
class ConstantCurvature:
    """One constant-curvature segment driven by ``n_cables`` equally spaced cables.

    Defaults are the thesis robot: 3 cables at 5 mm from the axis, 110 mm long, 0-10 mm of pull.
    All methods are vectorised and batch-first; a single ``(n,)`` / ``(3,)`` input gives an
    output without the batch axis. Its points are in its base frame (``frame == "base"``).

    ``forward``, ``pose`` and ``jacobian`` take numpy arrays or torch tensors: a tensor gives a
    tensor on its device and dtype, differentiable (:mod:`~tendonlab.kinematics.cc_torch`).
    They refuse displacements off the rails (``0 .. max_displacement`` mm, give or take 1e-9 mm
    of round-off) with a :class:`~tendonlab.rails.RailError` naming the row, the cable, the value
    and the limit; ``extrapolate=True`` evaluates the formula there anyway (a negative pull
    lengthens the cable; physically meaningless far from the rails).

    Example::

        model = ConstantCurvature()                     # the thesis robot
        tips = model.forward([[0.0, 2.0, 4.0]])         # (1, 3) mm, base frame
        d = model.inverse(tips)                         # (1, 3) mm, smallest cable at 0
        backbone = model.backbone([0.0, 2.0, 4.0])      # points along the robot, mm

    Rails and tensors::

        cc = ConstantCurvature()
        cc.forward([2.0, 0.0, 1.0])                        # (3,) mm
        cc.forward([12.0, 0.0, 0.0])                       # RailError: cable 1: 12 mm is above ...
        cc.forward([12.0, 0.0, 0.0], extrapolate=True)     # the formula beyond the rail
    """

    frame: ClassVar[str] = "base"
    n_cables: int = 3
    cable_radius: float = 5.0
    length: float = 110.0
    max_displacement: float = 10.0
    cable_angle_offset: float = 0.0
    rails: Rails = field(init=False, repr=False, compare=False)
    _cable_dirs: np.ndarray = field(init=False, repr=False, compare=False)
    _projection: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (self.cable_radius > 0 and self.length > 0):
            raise ValueError(
                f"cable_radius and length must be positive mm, got {self.cable_radius}, {self.length}"
            )
        object.__setattr__(self, "rails", Rails(self.n_cables, self.max_displacement))
        angles = self.cable_angles
        object.__setattr__(self, "_cable_dirs", np.stack([np.cos(angles), np.sin(angles)], axis=1))
        # Rows: b_x, b_y and the mean pull, as one (3, n) projection of the displacements.
        projection = np.vstack([self._cable_dirs.T, np.full(self.n_cables, 1.0 / self.n_cables)])
        object.__setattr__(self, "_projection", projection)

    # ----------------------------------------------------------------- geometry of the cables
    @property
    def cable_angles(self) -> np.ndarray:
        """``(n,)`` angle of each cable about z (rad), cable 1 first."""
        return cable_layout(self.n_cables, self.cable_angle_offset)

    def to_dict(self) -> dict:
        """``{"type": "ConstantCurvature", **constructor parameters}`` (mm, rad), JSON-ready."""
        return {
            "type": "ConstantCurvature",
            "n_cables": int(self.n_cables),
            "cable_radius": float(self.cable_radius),
            "length": float(self.length),
            "max_displacement": float(self.max_displacement),
            "cable_angle_offset": float(self.cable_angle_offset),
        }

    def _actions(self, d) -> tuple[np.ndarray, bool]:
        return as_batch(d, self.n_cables, "displacements")

    @staticmethod
    def _points(p) -> tuple[np.ndarray, bool]:
        return as_batch(p, 3, "tip positions")

    def _bend(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bending vector ``b`` (N, 2), half bending angle ``u`` (N,), arc length ``s`` (N,)."""
        b = d @ self._cable_dirs
        u = np.hypot(b[:, 0], b[:, 1]) / (self.n_cables * self.cable_radius)
        s = self.length - d.mean(axis=1)
        return b, u, s

    # ----------------------------------------------------------------------------- forward
    def forward(self, d, *, extrapolate: bool = False):
        """Tip position in the base frame. ``d``: ``(N, n)`` mm -> ``(N, 3)`` mm (a numpy array, or
        a torch tensor for a tensor ``d``). Off the rails: RailError unless ``extrapolate``."""
        if cc_torch.is_tensor(d):
            if not extrapolate:
                self.rails.check(d, what="forward kinematics")
            return cc_torch.forward(self, d)
        arr = np.asarray(d, dtype=float)
        if not extrapolate:
            self.rails.check(arr, what="forward kinematics")
        if arr.shape == (self.n_cables,):
            return self._forward_single(arr)
        arr, _ = self._actions(arr)
        out = np.empty((arr.shape[0], 3))
        # Blocks small enough for the temporaries to stay in cache: ~3x the speed of one pass.
        for start in range(0, arr.shape[0], _FORWARD_BLOCK):
            stop = start + _FORWARD_BLOCK
            out[start:stop] = self._forward_block(arr[start:stop])
        return out

    def _forward_block(self, d: np.ndarray) -> np.ndarray:
        nr = self.n_cables * self.cable_radius
        # One small matmul gives contiguous rows b_x, b_y and the mean pull.
        bx, by, mean = self._projection @ d.T
        u = np.sqrt(bx * bx + by * by)
        u *= 1.0 / nr
        # sin(u)/u has no cancellation for small u: only u == 0 needs the limit 1.
        sinc = np.divide(np.sin(u), u, out=np.ones_like(u), where=u > 0)
        s = self.length - mean
        block = np.empty((d.shape[0], 3))
        planar = sinc * sinc
        planar *= s
        planar *= 1.0 / nr
        block[:, 0] = planar * bx
        block[:, 1] = planar * by
        z = np.cos(u)
        z *= sinc
        z *= s
        block[:, 2] = z
        return block

    def _forward_single(self, d: np.ndarray) -> np.ndarray:
        """The same formula in scalar math: one point in a few microseconds."""
        dirs = self._cable_dirs
        bx = float(d @ dirs[:, 0])
        by = float(d @ dirs[:, 1])
        nr = self.n_cables * self.cable_radius
        u = math.hypot(bx, by) / nr
        s = self.length - float(d.sum()) / self.n_cables
        sinc = 1.0 - u * u / 6.0 if u < _SMALL_U else math.sin(u) / u
        planar = s * sinc * sinc / nr
        return np.array([planar * bx, planar * by, s * sinc * math.cos(u)])

    def arc_parameters(self, d) -> ArcParameters:
        """Arc parameters (eq. 4.3-4.5, in the stable form) of ``(N, n)`` displacements."""
        arr, _ = self._actions(d)
        b, u, s = self._bend(arr)
        theta = 2.0 * u
        return ArcParameters(kappa=theta / s, phi=np.arctan2(b[:, 1], b[:, 0]), theta=theta, length=s)

    def pose(self, d, *, extrapolate: bool = False):
        """``T_base_tip`` of eq. 4.2: ``(N, n)`` mm -> ``(N, 4, 4)`` (translation in mm); a tensor
        for a tensor ``d``. Off the rails: RailError unless ``extrapolate``."""
        if not extrapolate:
            self.rails.check(d, what="pose")
        if cc_torch.is_tensor(d):
            return cc_torch.pose(self, d)
        arr, single = self._actions(d)
        arc = self.arc_parameters(arr)
        cp, sp = np.cos(arc.phi), np.sin(arc.phi)
        ct, st = np.cos(arc.theta), np.sin(arc.theta)
        T = np.zeros((arr.shape[0], 4, 4))
        T[:, 0, :3] = np.stack([cp * ct, -sp, cp * st], axis=1)
        T[:, 1, :3] = np.stack([sp * ct, cp, sp * st], axis=1)
        T[:, 2, :3] = np.stack([-st, np.zeros_like(st), ct], axis=1)
        T[:, :3, 3] = self.forward(arr, extrapolate=True)
        T[:, 3, 3] = 1.0
        return T[0] if single else T

    def backbone(self, d, points: int = 20) -> np.ndarray:
        """Points along the arc from base to tip: ``(N, n)`` mm -> ``(N, points, 3)`` mm."""
        if points < 2:
            raise ValueError(f"points must be >= 2, got {points}")
        arr, single = self._actions(d)
        b, u, s = self._bend(arr)
        frac = np.linspace(0.0, 1.0, points)[None, :]  # fraction of the arc length
        uf = u[:, None] * frac
        sinc = _sinc(uf)
        sf = s[:, None] * frac
        # The arc up to fraction f has bending vector f*b: same formula as the tip.
        planar = sf * sinc * sinc * frac / (self.n_cables * self.cable_radius)
        out = np.empty((arr.shape[0], points, 3))
        out[..., 0] = planar * b[:, 0:1]
        out[..., 1] = planar * b[:, 1:2]
        out[..., 2] = sf * sinc * np.cos(uf)
        return out[0] if single else out

    # ---------------------------------------------------------------------------- jacobian
    def jacobian(self, d, *, extrapolate: bool = False):
        """d(tip)/d(displacements): ``(N, n)`` mm -> ``(N, 3, n)`` (mm/mm), analytic; a tensor for
        a tensor ``d``. Off the rails: RailError unless ``extrapolate``.

        With ``c = 1/(n r)``, ``u = c|b|``, ``f = sinc(u)^2`` and ``g = sinc(u) cos(u) = sinc(2u)``:
        ``dp_xy/dd_j = -p_xy/(n s) + s (c^3 (f'/u) (b.e_j) b + c f e_j)`` and
        ``dp_z/dd_j = -p_z/(n s) + s c^2 (g'/u) (b.e_j)``; ``f'/u`` and ``g'/u`` are finite at 0.
        """
        if not extrapolate:
            self.rails.check(d, what="jacobian")
        if cc_torch.is_tensor(d):
            return cc_torch.jacobian(self, d)
        arr, single = self._actions(d)
        n = self.n_cables
        c = 1.0 / (n * self.cable_radius)
        b, u, s = self._bend(arr)
        sinc = _sinc(u)
        f = sinc * sinc
        f_slope = 2.0 * sinc * _sinc_slope_over_u(u)  # f'(u) / u
        g_slope = 4.0 * _sinc_slope_over_u(2.0 * u)  # g'(u) / u
        tip = self.forward(arr, extrapolate=True)
        be = b @ self._cable_dirs.T  # (N, n): b . e_j
        J = np.empty((arr.shape[0], 3, n))
        J[:, :2, :] = (
            -tip[:, :2, None] / (n * s[:, None, None])
            + s[:, None, None] * c**3 * f_slope[:, None, None] * b[:, :, None] * be[:, None, :]
            + (s * c * f)[:, None, None] * self._cable_dirs.T[None, :, :]
        )
        J[:, 2, :] = -tip[:, 2:3] / (n * s[:, None]) + (s * c * c * g_slope)[:, None] * be
        return J[0] if single else J

    # ----------------------------------------------------------------------------- inverse
    def canonical(self, d) -> np.ndarray:
        """The same bend with the smallest displacement at zero (removes the equal pull)."""
        arr, single = self._actions(d)
        out = arr - arr.min(axis=1, keepdims=True)
        return out[0] if single else out

    def _bend_to_canonical(self, b: np.ndarray) -> np.ndarray:
        """Canonical displacements with bending vector ``b`` (N, 2): ``(2/n) b.e_i`` shifted to 0."""
        v = (2.0 / self.n_cables) * (b @ self._cable_dirs.T)
        return v - v.min(axis=1, keepdims=True)

    def inverse(self, p, *, tol: float = 1e-3, on_miss: str = "raise") -> np.ndarray:
        """Canonical displacements (smallest at zero) whose tip is ``p``.

        ``p``: ``(N, 3)`` mm in the base frame -> ``(N, n)`` mm. Canonical actions reach a
        surface (the equal pull that would compress the backbone is not used), so a point off
        that surface by more than ``tol`` mm, or needing more than the rail, is outside the
        workspace: ``on_miss="raise"`` raises :class:`WorkspaceError` naming the first such row;
        ``on_miss="project"`` returns the actions of the nearest reachable point instead.

        For n = 3 the canonical action of a reachable tip is unique. For n > 3 other actions reach
        the same bend (more cables pulled); this returns the cosine distribution
        ``d_i = (2/n) b.e_i - min``, and "reachable" means reachable by that family.
        """
        if on_miss not in ("raise", "project"):
            raise ValueError(f"on_miss must be 'raise' or 'project', got {on_miss!r}")
        pts, single = self._points(p)
        if not np.isfinite(pts).all():
            row = int(np.argwhere(~np.isfinite(pts))[0][0])
            raise WorkspaceError(f"tip position row {row}: {pts[row]} is not finite")
        rho = np.hypot(pts[:, 0], pts[:, 1])
        u = np.arctan2(rho, pts[:, 2])  # half bending angle: the chord makes angle u with z
        phi = np.arctan2(pts[:, 1], pts[:, 0])
        bnorm = u * self.n_cables * self.cable_radius
        b = bnorm[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        d = self._bend_to_canonical(b)
        miss = np.linalg.norm(self.forward(d, extrapolate=True) - pts, axis=1)  # `over` is checked below
        over = d.max(axis=1) > self.max_displacement + ROUNDOFF_MM
        bad = (miss > tol) | over
        d = np.where(over[:, None], d, np.minimum(d, self.max_displacement))  # round-off only
        if not bad.any():
            return d[0] if single else d
        if on_miss == "project":
            d[bad] = self._project(pts[bad], b[bad])
            return d[0] if single else d
        row = int(np.argmax(bad))
        if over[row]:
            cable = int(np.argmax(d[row])) + 1
            reason = (
                f"needs {d[row].max():.3f} mm on cable {cable}, above the rail maximum "
                f"{self.max_displacement:g} mm"
            )
        else:
            reason = f"is {miss[row]:.3f} mm off the reachable surface (tolerance {tol:g} mm)"
        raise WorkspaceError(f"tip position row {row} {pts[row].round(3).tolist()} {reason}")

    def _project(self, pts: np.ndarray, b: np.ndarray, iterations: int = 50) -> np.ndarray:
        """Canonical actions of the reachable points nearest ``pts``: Gauss-Newton over the bend.

        ``pts`` ``(N, 3)`` mm, ``b`` ``(N, 2)`` their chord-direction bends -> ``(N, n)`` mm.
        The canonical action is piecewise linear in ``b`` with kinks where the slack cable
        changes (the straight pose is where all three faces meet), so a linearised step can point
        the wrong way: each step is kept only if it brings the tip closer, else halved
        (backtracking). Two starts, the chord-direction guess and the straight pose, and the
        closer result wins. Each step is kept on the rails by shrinking the bend, which keeps the
        direction and moves along the rail boundary.
        """
        result = solve(
            lambda bend, rows: self.forward(self._bend_to_canonical(bend), extrapolate=True) - pts[rows],
            np.stack([b, np.zeros_like(b)], axis=1),
            jacobian=self._bend_jacobian,
            project=self._clamp_bend,
            damping=1e-9,
            max_iterations=iterations,
            tries=12,
            min_decrease=1e-13,
        )
        d = self._bend_to_canonical(result.solution)
        return np.minimum(d, self.max_displacement)  # _clamp_bend leaves only float round-off above

    def _bend_jacobian(self, b: np.ndarray, rows=None) -> np.ndarray:
        """d(tip)/d(bend) ``(N, 3, 2)`` (mm/mm) of the canonical action of bends ``b`` ``(N, 2)``,
        on the face of the current slack cable."""
        n = self.n_cables
        v = (2.0 / n) * (b @ self._cable_dirs.T)
        lowest = v.argmin(axis=1)
        dd_db = (2.0 / n) * (self._cable_dirs[None, :, :] - self._cable_dirs[lowest][:, None, :])
        return self.jacobian(v - v.min(axis=1, keepdims=True), extrapolate=True) @ dd_db

    def _clamp_bend(self, b: np.ndarray) -> np.ndarray:
        """Shrink bends ``(N, 2)`` whose canonical action leaves the rail, keeping their direction."""
        span = self._bend_to_canonical(b).max(axis=1)
        scale = np.where(span > self.max_displacement, self.max_displacement / np.maximum(span, 1e-300), 1.0)
        return b * scale[:, None]
