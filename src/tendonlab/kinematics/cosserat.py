"""Static Cosserat-rod model of a tendon-driven continuum robot (Rucker & Webster 2011).

:class:`CosseratRod` offers the interface of every kinematic model (``rails``, ``forward``,
``jacobian``, ``backbone``, ``pose``, ``inverse``, ``canonical``, ``to_dict``) with the conventions
of :class:`~tendonlab.kinematics.ConstantCurvature`: base frame with z along the straight robot,
cable ``i`` of a segment at ``pi/2 + angle_offset + 2 pi (i-1)/n`` about z, displacements ``>= 0``
mm of pull from home, batch-first ``(N, n)`` in and ``(N, 3)`` mm out.

Physics: one or more :class:`RodSegment` (length, stiffness EI/GJ/EA/GA, self-weight), each with
the tendons that terminate at its end; distal tendons pass through the proximal segments, routed
parallel to the backbone, held along it (``routing="fully"``) or at spacer disks
(``routing="disks"``). Gravity in any direction, a point load at the tip. The tendons are
displacement-controlled: their tensions are solved so that each tendon's path in the rod plus its
stretch (``compliance`` mm/N) equals its commanded length; a tendon cannot push unless
``tendons_push`` (it goes slack). The numerics (batched RK4 shooting in torch float64, Newton on
the boundary conditions with the library's one solver) live in
:mod:`tendonlab.kinematics.cosserat_ode`, :mod:`~tendonlab.kinematics.cosserat_disks` and
:mod:`~tendonlab.kinematics.cosserat_solve`.

With parallel tendons, inextensible cables and no external load the rod bends with exactly
constant curvature and reproduces the constant-curvature model's tip for every command whose
tendons all stay taut (a known property of the model); gravity, tip loads, slack and tendon
compliance are what it adds.

Examples
--------
>>> rod = CosseratRod()
>>> rod.forward([0.0, 0.0, 0.0]).round(6).tolist()
[0.0, 0.0, 110.0]
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch

from tendonlab.kinematics.base import WorkspaceError, as_batch
from tendonlab.kinematics.cosserat_inverse import rod_inverse
from tendonlab.kinematics.cosserat_segment import RodSegment
from tendonlab.kinematics.cosserat_solve import RodSolution, fd_sensitivities, linear_start, patch_rows, sensitivities, shoot, solve_rod
from tendonlab.kinematics.cosserat_tensors import RodTensors, resample_backbone, unknown_count
from tendonlab.rails import Rails

__all__ = ["CosseratRod", "RodSegment"]

#: Remembered solutions (latest first) that warm-start later solves.
_WARM_ROWS = 40_000
#: A remembered command within this distance (mm, Euclidean over the cables) warm-starts a new one.
WARM_RADIUS = 1.5
#: Batches from this size on (under load, nothing remembered) are solved in two passes.
_TWO_PASS = 2048
#: Every how many rows the first pass takes.
_TWO_PASS_EVERY = 8
#: Above this :meth:`CosseratRod.load_number` a fresh batch is solved by continuation in the loads.
HEAVY_LOAD = 1.0


def _per_tendon(value, n: int, name: str) -> tuple:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    if not np.isfinite(arr).all():
        raise ValueError(f"CosseratRod.{name} must be finite, got {value}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class CosseratRod:
    """A tendon-driven Cosserat rod of one or more segments (see the module docstring).

    ``segments``: :class:`RodSegment` from base to tip; ``routing``: ``"fully"`` or ``"disks"``;
    ``gravity``: unit direction in the base frame; ``tip_force`` N and ``tip_moment`` N mm in the
    base frame; ``compliance`` mm/N and ``slack`` mm (negative: preload) per tendon or one for
    all; ``tendons_push``: allow negative tension (no slack); ``marker`` mm: the tracked point in
    the tip frame; ``max_displacement`` mm; ``steps``: RK4 steps per segment; ``tolerance``: of the
    dimensionless boundary residual.

    Examples
    --------
    >>> rod = CosseratRod()
    >>> rod.n_cables, rod.length, rod.unknowns
    (3, 110.0, 9)
    >>> rod.forward([[0.0, 2.0, 0.0]]).round(2)
    array([[-12.55,  -7.25, 108.04]])
    """

    segments: tuple = (RodSegment(),)
    routing: str = "fully"
    gravity: tuple = (0.0, 0.0, -1.0)
    tip_force: tuple = (0.0, 0.0, 0.0)
    tip_moment: tuple = (0.0, 0.0, 0.0)
    compliance: float | tuple = 0.0
    slack: float | tuple = 0.0
    tendons_push: bool = False
    marker: tuple = (0.0, 0.0, 0.0)
    max_displacement: float = 10.0
    steps: int = 16
    tolerance: float = 1e-11
    rails: Rails = field(init=False, repr=False, compare=False)
    _memory: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs or not all(isinstance(s, RodSegment) for s in segs):
            raise ValueError(f"CosseratRod.segments must be one or more RodSegment, got {self.segments!r}")
        object.__setattr__(self, "segments", segs)
        if self.routing not in ("fully", "disks"):
            raise ValueError(f"CosseratRod.routing must be 'fully' or 'disks', got {self.routing!r}")
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (3,) or not abs(np.linalg.norm(g) - 1.0) < 1e-9:
            raise ValueError(f"CosseratRod.gravity must be a unit 3-vector (base frame), got {self.gravity}")
        for name in ("tip_force", "tip_moment", "marker", "gravity"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.isfinite(v).all():
                raise ValueError(f"CosseratRod.{name} must be 3 finite numbers, got {getattr(self, name)}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        n = self.n_cables
        object.__setattr__(self, "compliance", _per_tendon(self.compliance, n, "compliance"))
        object.__setattr__(self, "slack", _per_tendon(self.slack, n, "slack"))
        if min(self.compliance) < 0:
            raise ValueError(f"CosseratRod.compliance must be >= 0 mm/N, got {list(self.compliance)}")
        if int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"CosseratRod.steps must be an integer >= 1, got {self.steps}")
        object.__setattr__(self, "rails", Rails(n, self.max_displacement))
        object.__setattr__(self, "_memory", {})

    # ------------------------------------------------------------------------ structure
    @property
    def n_cables(self) -> int:
        """Number of tendons, all segments (segment 1's first)."""
        return sum(s.n_tendons for s in self.segments)

    @property
    def length(self) -> float:
        """Total length of the rod (mm)."""
        return float(sum(s.length for s in self.segments))

    def tensors(self, overrides: dict | None = None) -> RodTensors:
        """The rod as :class:`~tendonlab.kinematics.cosserat_ode.RodTensors`; ``overrides`` replaces
        entries with per-configuration tensors (``"EI"``: list per segment, ``"rx"``/``"ry"``
        ``(n, B)``, ...), as the calibration does for its parameter derivatives."""
        o = overrides or {}
        T = lambda x: torch.as_tensor(np.asarray(x, dtype=float), dtype=torch.float64)
        offs = np.concatenate([s.offsets() for s in self.segments])
        r = np.zeros((3, len(offs), 1))
        r[0, :, 0], r[1, :, 0] = offs[:, 0], offs[:, 1]
        ends = tuple(k for k, s in enumerate(self.segments) for _ in range(s.n_tendons))
        seg = self.segments
        col = lambda v: T(np.asarray(v, dtype=float).reshape(-1, 1))
        kse = o.get("kse", [col([s.shear_stiffness, s.shear_stiffness, s.axial_stiffness]) for s in seg])
        kbt = o.get("kbt", [col([s.bending_stiffness, s.bending_stiffness, s.torsional_stiffness]) for s in seg])
        total = self.length
        F = seg[0].bending_stiffness / total**2
        return RodTensors(
            lengths=list(o.get("lengths", [T(s.length) for s in seg])),
            steps=[int(self.steps)] * len(seg),
            kse=list(kse),
            kbt=list(kbt),
            weight=list(o.get("weight", [T(s.weight) for s in seg])),
            disks=[int(s.disks) if self.routing == "disks" else 0 for s in seg],
            r=o.get("r", T(r)),
            ends=ends,
            compliance=o.get("compliance", col(self.compliance)),
            slack=o.get("slack", col(self.slack)),
            gravity=o.get("gravity", col(self.gravity)),
            tip_force=o.get("tip_force", col(self.tip_force)),
            tip_moment=o.get("tip_moment", col(self.tip_moment)),
            marker=o.get("marker", col(self.marker)),
            force_scale=F,
            moment_scale=F * total,
            length_scale=1.0,
            can_push=bool(self.tendons_push),
        )

    @property
    def unknowns(self) -> int:
        """Number of shooting unknowns of one configuration."""
        return unknown_count(self.tensors())

    # -------------------------------------------------------------------------- solving
    def _actions(self, d) -> tuple[np.ndarray, bool]:
        arr, single = as_batch(d, self.n_cables, "displacements")
        if not np.isfinite(arr).all():
            row = int(np.argmax(~np.isfinite(arr).all(axis=1)))
            raise ValueError(f"displacements row {row}: {arr[row].tolist()} is not finite")
        return arr, single

    def solve(self, d, *, start=None) -> RodSolution:
        """Solve the rod for commands ``d`` ``(N, n)`` mm: a
        :class:`~tendonlab.kinematics.cosserat_solve.RodSolution` (unknowns, tensions N, tips mm).

        ``start`` ``(N, m)``: unknowns to start from. By default each row starts from the closed
        form of the straight rod (exact without loads), or, under load, from the nearest command
        solved before (within :data:`WARM_RADIUS` mm) moved along its tangent: along a path every
        command starts from the last one. A large batch under load is solved in two passes, a
        sample of its rows first and the rest from their nearest solved neighbour (a warm start
        along a grid); under heavy loads (:meth:`load_number` above :data:`HEAVY_LOAD`) the first
        rows are found by continuation in the loads.
        """
        arr, _ = self._actions(d)
        mem = self._memory
        key = arr.tobytes()
        if start is None and mem.get("key") == key:
            return mem["solution"]
        rod = self.tensors()
        if start is not None:
            sol = solve_rod(rod, arr, start=np.asarray(start, dtype=float), tolerance=self.tolerance)
        elif self._unloaded():
            sol = solve_rod(rod, arr, tolerance=self.tolerance)
        elif "actions" not in mem and (len(arr) >= _TWO_PASS or self.load_number() > HEAVY_LOAD):
            heavy = self.load_number() > HEAVY_LOAD
            first = np.arange(0, len(arr), _TWO_PASS_EVERY if len(arr) >= _TWO_PASS else 1)
            sol = self._continuation(arr[first]) if heavy else solve_rod(rod, arr[first], tolerance=self.tolerance)
            if len(first) < len(arr):
                self._remember(arr[first], sol)
                sol = solve_rod(rod, arr, start=self._warm(rod, arr), tolerance=self.tolerance)
        else:
            sol = solve_rod(rod, arr, start=self._warm(rod, arr), tolerance=self.tolerance)
        if not sol.converged.all():  # a warm start too far: the closed form for those rows
            patch_rows(sol, lambda bad: solve_rod(rod.take(bad), arr[bad], tolerance=self.tolerance))
        if not sol.converged.all():  # heavy loads: continuation from a fraction of them
            patch_rows(sol, lambda bad: self._continuation(arr[bad]))
        if not sol.converged.all():
            row = int(np.argmax(~sol.converged))
            err = float(np.linalg.norm(sol.residual[row]))
            raise WorkspaceError(
                f"Cosserat rod: the boundary-value problem of command row {row} {arr[row].round(4).tolist()} did not "
                f"converge (residual {err:.2e}, tolerance {self.tolerance:g})"
            )
        mem.update(key=key, solution=sol)
        self._remember(arr, sol)
        return sol

    def load_number(self) -> float:
        """How strongly the loads bend the rod: ``(w L^3 + |F| L^2 + |M| L) / EI`` (dimensionless,
        the largest over the segments, with the whole rod's length ``L``)."""
        L = self.length
        tip = float(np.linalg.norm(self.tip_force)) * L**2 + float(np.linalg.norm(self.tip_moment)) * L
        return max((s.weight * L**3 + tip) / s.bending_stiffness for s in self.segments)

    def _continuation(self, arr: np.ndarray, steps: int = 4, most: int = 32) -> RodSolution:
        """Solve under growing fractions of the loads (``steps`` equal ones), each from the last
        solution; rows that fail on the way are solved again with twice the steps (up to ``most``)."""
        sol = None
        for f in np.linspace(0.0, 1.0, steps + 1)[1:]:
            scaled = replace(self, segments=tuple(replace(s, weight=s.weight * f) for s in self.segments),
                             tip_force=tuple(f * v for v in self.tip_force), tip_moment=tuple(f * v for v in self.tip_moment))
            last = sol
            # On the way only a start for the next fraction is needed; a row that does not converge
            # in a few steps goes to the finer continuation instead of using up the iterations.
            final = f == 1.0
            sol = solve_rod(scaled.tensors(), arr, start=None if sol is None else sol.unknowns,
                            tolerance=self.tolerance if final else 1e-6, max_iterations=25 if final else 10)
            if last is not None:
                sol.converged &= last.converged  # a row lost on the way is not trusted at the end
        if not sol.converged.all() and steps * 2 <= most:
            patch_rows(sol, lambda bad: self._continuation(arr[bad], steps * 2, most))
        return sol

    def _unloaded(self) -> bool:
        """No weight and no tip load: the closed-form start is exact."""
        return all(s.weight == 0 for s in self.segments) and not any(self.tip_force) and not any(self.tip_moment)

    def _remember(self, arr: np.ndarray, sol: RodSolution) -> None:
        """Keep the latest solutions (commands, unknowns, tangents) as warm starts."""
        from scipy.spatial import cKDTree

        mem = self._memory
        keep = np.isfinite(sol.tangent).all(axis=(1, 2)) & sol.converged
        acts, ys, ts = arr[keep], sol.unknowns[keep], sol.tangent[keep]
        if "actions" in mem:
            acts = np.concatenate([acts, mem["actions"]])[:_WARM_ROWS]
            ys = np.concatenate([ys, mem["unknowns"]])[:_WARM_ROWS]
            ts = np.concatenate([ts, mem["tangents"]])[:_WARM_ROWS]
        if len(acts):
            mem.update(actions=acts, unknowns=ys, tangents=ts, tree=cKDTree(acts))

    def _warm(self, rod, arr: np.ndarray) -> np.ndarray:
        """Starts ``(N, m)``: the nearest remembered solution moved along its tangent, or the closed form."""
        y0 = linear_start(rod, arr)
        mem = self._memory
        if "tree" not in mem:
            return y0
        dist, idx = mem["tree"].query(arr)
        near = dist <= WARM_RADIUS
        if near.any():
            step = arr[near] - mem["actions"][idx[near]]
            y0[near] = mem["unknowns"][idx[near]] + np.einsum("nmk,nk->nm", mem["tangents"][idx[near]], step)
        return y0

    def _on_rails(self, arr: np.ndarray, extrapolate: bool, what: str) -> None:
        """RailError (:meth:`~tendonlab.rails.Rails.check`'s) for commands off the rails, beyond
        1e-9 mm of round-off, unless ``extrapolate`` (the rod is solved there all the same: a
        negative pull lets a tendon out)."""
        if not extrapolate:
            self.rails.check(arr, what=what)

    def forward(self, d, *, extrapolate: bool = False) -> np.ndarray:
        """Tip (marker) position in the base frame: ``(N, n)`` mm -> ``(N, 3)`` mm; off the rails
        a RailError unless ``extrapolate``."""
        arr, single = self._actions(d)
        self._on_rails(arr, extrapolate, "forward kinematics")
        tip = self.solve(arr).tip
        return tip[0] if single else tip

    def jacobian(self, d, *, exact: bool = True, extrapolate: bool = False) -> np.ndarray:
        """d(tip)/d(displacements) ``(N, 3, n)`` (mm/mm): implicit differentiation of the solved
        boundary-value problem, its derivatives by reverse-mode automatic differentiation
        (``exact=False``: forward differences on a coarser grid, several times cheaper, for search
        directions). Where a tendon is slack its column is zero. Off the rails a RailError unless
        ``extrapolate``."""
        arr, single = self._actions(d)
        self._on_rails(arr, extrapolate, "jacobian")
        sol = self.solve(arr)
        J = (sensitivities if exact else fd_sensitivities)(self.tensors(), sol.unknowns, arr)
        return J[0] if single else J

    def _shot(self, arr: np.ndarray):
        sol = self.solve(arr)
        rod = self.tensors()
        return shoot(rod, torch.as_tensor(sol.unknowns), torch.as_tensor(arr), record=True)

    def pose(self, d, *, extrapolate: bool = False) -> np.ndarray:
        """``T_base_tip`` ``(N, 4, 4)`` of commands ``(N, n)`` mm (translation: the marker, mm); off
        the rails a RailError unless ``extrapolate``."""
        arr, single = self._actions(d)
        self._on_rails(arr, extrapolate, "pose")
        shot = self._shot(arr)
        T = np.zeros((len(arr), 4, 4))
        T[:, :3, :3] = shot.rotation.numpy()
        T[:, :3, 3] = shot.tip.numpy()
        T[:, 3, 3] = 1.0
        return T[0] if single else T

    def backbone(self, d, points: int = 20) -> np.ndarray:
        """``points`` points ``(N, points, 3)`` mm along the backbone, base to tip, at equal
        fractions of the reference arc length (cubic Hermite between the integration points)."""
        if points < 2:
            raise ValueError(f"points must be >= 2, got {points}")
        arr, single = self._actions(d)
        shot = self._shot(arr)
        out = resample_backbone(shot, points)
        return out[0] if single else out

    def tensions(self, d) -> np.ndarray:
        """Tendon tensions ``(N, n)`` N of commands ``(N, n)`` mm (0 where a tendon is slack)."""
        arr, single = self._actions(d)
        t = self.solve(arr).tension
        return t[0] if single else t

    # -------------------------------------------------------------------------- inverse
    def canonical(self, d) -> np.ndarray:
        """Commands with the smallest pull of each segment's tendons at zero, ``(N, n)`` mm.

        Pulling all tendons of a segment equally mostly compresses it; unlike the
        constant-curvature model the rod's tip moves a little with that compression.
        """
        arr, single = self._actions(d)
        out = arr.copy()
        start = 0
        for s in self.segments:
            sl = slice(start, start + s.n_tendons)
            if s.n_tendons:
                out[:, sl] -= out[:, sl].min(axis=1, keepdims=True)
            start += s.n_tendons
        return out[0] if single else out

    def inverse(self, p, *, tol: float = 1e-3, on_miss: str = "raise") -> np.ndarray:
        """Canonical commands ``(N, n)`` mm whose tips reach ``p`` ``(N, 3)`` mm (base frame): see
        :func:`~tendonlab.kinematics.cosserat_inverse.rod_inverse`; a target farther than ``tol``
        mm from what the rod reaches raises :class:`~tendonlab.kinematics.WorkspaceError`
        (``on_miss="raise"``) or gets the commands of the nearest reachable point
        (``on_miss="project"``)."""
        return rod_inverse(self, p, tol=tol, on_miss=on_miss)

    # ---------------------------------------------------------------------- persistence
    def to_dict(self) -> dict:
        """``{"type": "CosseratRod", ...}``: every constructor parameter (mm, N, rad), JSON-ready."""
        out = {k: v for k, v in asdict(self).items() if k not in ("rails", "_memory", "segments")}
        out["segments"] = [
            {**asdict(s), "tendon_radius": s.tendon_radius if np.ndim(s.tendon_radius) == 0 else list(s.tendon_radius),
             "tendon_angles": None if s.tendon_angles is None else list(s.tendon_angles)}
            for s in self.segments
        ]
        for k in ("gravity", "tip_force", "tip_moment", "marker", "compliance", "slack"):
            out[k] = list(out[k])
        return {"type": "CosseratRod", "n_cables": self.n_cables, **out}

    @classmethod
    def from_dict(cls, data: dict) -> CosseratRod:
        """The rod :meth:`to_dict` wrote (a ``KeyError``/``ValueError`` names a bad field)."""
        body = {k: v for k, v in data.items() if k not in ("type", "n_cables")}
        segs = tuple(
            RodSegment(**{**s, "tendon_radius": tuple(s["tendon_radius"]) if isinstance(s["tendon_radius"], list) else s["tendon_radius"],
                          "tendon_angles": None if s.get("tendon_angles") is None else tuple(s["tendon_angles"])})
            for s in body.pop("segments")
        )
        for k in ("gravity", "tip_force", "tip_moment", "marker", "compliance", "slack"):
            if k in body:
                body[k] = tuple(body[k])
        return cls(segments=segs, **body)

    def with_parameters(self, **changes) -> CosseratRod:
        """A copy with changed fields (a new solution memory)."""
        return replace(self, **changes)
