"""Redundant actuation: with more than three cables a tip target leaves the command free in
``n - 3`` directions; a secondary objective picks one command. Three objectives, one search:

* the **least total pull** (:func:`least_pull`): of all commands on the rails whose tip is the
  target, the one with the smallest ``sum_i d_i`` (mm);
* the **least taut pull** (:func:`least_taut_pull`): the same among the commands that keep every
  cable taut (a multi-segment robot's distal cables go slack where they are pulled less than the
  proximal segments shorten their path), each segment compressed by at least a ``margin`` (mm):
  the pretension real tendon robots run with. Tautness is a linear inequality on the command
  (:func:`taut_margins`), held in the same search as a one-sided penalty of fixed weight one (an
  active set: zero where it holds) in every stage and every polish, and only taut commands
  count as reaching the target;
* the **least angle** to a desired tip direction (:func:`least_angle`): of all commands on the
  rails whose tip is the target, the one whose tip tangent (the third column of the model's
  ``pose``) is closest in angle to a given unit vector. The tip position takes three of the
  command's degrees of freedom; a direction asks two more (a two-segment robot of six cables has
  six: two bends and a compression per segment), so at a given position some directions are met
  exactly, and the others as closely as the rails allow: the angle achieved is reported.

All are found with the one solver (:func:`~tendonlab.kinematics.solver.solve`): box-bounded
damped Gauss-Newton on the tip residual extended by ``sqrt(w)`` times the objective's residual
(``sum_i d_i``; the tangent minus the desired direction), for decreasing weights ``w``
(:data:`PULL_WEIGHTS`, :data:`DIRECTION_WEIGHTS`), each stage followed by a polish on the tip
alone (it moves the command by the least amount that removes the remaining miss) and kept only if
it still reaches the target with a better objective, from several starts: the commands of nearby
tips of a coarse grid (:func:`pull_starts`: those of least pull first; :func:`direction_starts`:
nearest in tip and direction together). The start that reaches the target (within ``tol``) with
the best objective wins.

:func:`feasible_alternatives` gives other commands that reach the same tips (the solver on the
tip alone from random starts): what a check of the objective compares against.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from tendonlab.kinematics.base import KinematicModel, WorkspaceError, as_batch
from tendonlab.kinematics.grid import action_grid, coarse_step
from tendonlab.kinematics.solver import SolveResult, box_step, forward_differences, solve

__all__ = ["DIRECTION_SCALE_MM", "DIRECTION_WEIGHTS", "PULL_WEIGHTS", "DirectionResult", "direction_starts",
           "feasible_alternatives", "least_angle", "least_pull", "least_taut_pull", "pull_starts", "taut_margins",
           "tip_angle", "tip_tangent", "total_pull"]

#: Weights ``w`` (1/mm^0: mm^2 of tip miss per mm^2 of total pull) of the pull term, in turn.
PULL_WEIGHTS = (1e-2, 1e-4, 1e-6)
#: Weights ``w`` (mm^2 of tip miss per unit^2 of tangent minus direction) of the direction term, in turn.
DIRECTION_WEIGHTS = (1e2, 1.0, 1e-2)
#: mm of tip distance that weigh as much as a unit of tangent difference when starts are picked.
DIRECTION_SCALE_MM = 50.0
#: Step (mm) of the forward differences of the tip tangent.
TANGENT_FD_STEP = 1e-6
#: Gauss-Newton steps per weight and for the final polish.
STAGE_ITERATIONS = 40
#: Grid tips near a target whose commands are candidate starts, and the most grid actions sampled.
NEIGHBOURS = 64
MAX_SAMPLES = 40_000
#: The polish stops at this fraction of the tolerance of a target's miss.
POLISH_FRACTION = 1e-4
#: Halvings of a step tried by the pull stages and by the polish.
PULL_TRIES, POLISH_TRIES = 10, 16


def total_pull(d) -> np.ndarray:
    """``(N,)`` mm: the total pull ``sum_i d_i`` of commands ``(N, n)`` mm (the least-pull objective).

    Examples
    --------
    >>> total_pull(np.array([[0.0, 2.0, 3.0], [1.0, 0.0, 0.0]]))
    array([5., 1.])
    """
    return np.atleast_2d(np.asarray(d, dtype=float)).sum(axis=1)


def tip_tangent(model, d) -> np.ndarray:
    """``(N, 3)``: the unit tangent of the backbone at the tip (the third column of ``model.pose``,
    base frame) of commands ``(N, n)`` mm.

    Examples
    --------
    >>> from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
    >>> tip_tangent(PiecewiseConstantCurvature(), [[0.0] * 6]).tolist()
    [[0.0, 0.0, 1.0]]
    """
    T = np.asarray(model.pose(np.atleast_2d(np.asarray(d, dtype=float))), dtype=float)
    return T.reshape(-1, 4, 4)[:, :3, 2]


def tip_angle(model, d, directions) -> np.ndarray:
    """``(N,)`` rad: the angle between the tip tangent of commands ``(N, n)`` mm and unit
    ``directions`` ``(N, 3)`` (or one ``(3,)`` for all), ``2 asin(|t - u| / 2)`` (exact near 0).

    Examples
    --------
    >>> from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
    >>> tip_angle(PiecewiseConstantCurvature(), [[0.0] * 6], [1.0, 0.0, 0.0]).round(6).tolist()
    [1.570796]
    """
    chord = np.linalg.norm(tip_tangent(model, d) - np.asarray(directions, dtype=float), axis=-1)
    return 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))


class _Pull:
    """The least-pull objective of :func:`_solve_from`: residual ``sum d`` ``(M, 1)`` mm, its value the same."""

    def residual(self, model, d, rows):
        return d.sum(axis=1, keepdims=True)

    def jacobian(self, model, d, rows):
        return np.ones((len(d), 1, d.shape[1]))

    def value(self, model, d, rows):
        return d.sum(axis=1)

    def subset(self, idx):
        return self


@dataclass(frozen=True)
class _Direction:
    """The least-angle objective of :func:`_solve_from`: residual tip tangent minus the problem's
    unit direction ``(M, 3)``, its Jacobian by forward differences, its value the angle (rad)."""

    directions: np.ndarray  # (N, 3) unit

    def residual(self, model, d, rows):
        return tip_tangent(model, d) - self.directions[rows]

    def jacobian(self, model, d, rows):
        limit = model.rails.max_displacement
        return forward_differences(lambda x, idx: self.residual(model, x, idx), d, rows, self.residual(model, d, rows),
                                   h=TANGENT_FD_STEP, project=lambda x: np.clip(x, 0.0, limit), upper=limit)

    def value(self, model, d, rows):
        return tip_angle(model, d, self.directions[rows])

    def subset(self, idx):
        return _Direction(self.directions[idx])


def taut_margins(d, cables_per_segment: int) -> np.ndarray:
    """``(N, m)`` mm: the compression each segment's cables ask of its arc, commands ``(N, m n)``
    mm of ``m`` segments of ``n = cables_per_segment`` cables (segment 1's first, as
    :class:`~tendonlab.kinematics.PiecewiseConstantCurvature` numbers them), when the proximal
    segments are taut: the mean pull of segment ``j``'s cables less that of segment ``j - 1``'s.

    Every cable is taut (``slack(d) == 0``, evenly spaced cables, three a segment) exactly where
    every entry is ``>= 0``: a segment of taut proximal segments is compressed by its entry, and
    one whose entry is negative is slack. The geometry (lengths, radii, offsets) plays no part.

    Examples
    --------
    >>> taut_margins([[3.0, 3.0, 3.0, 1.0, 0.0, 0.0], [1.0, 2.0, 0.0, 4.0, 2.0, 3.0]], 3).tolist()
    [[3.0, -2.6666666666666665], [1.0, 2.0]]
    """
    arr = np.atleast_2d(np.asarray(d, dtype=float))
    n = int(cables_per_segment)
    if n != cables_per_segment or n < 1 or arr.shape[1] % n:
        raise ValueError(f"cables_per_segment must divide the {arr.shape[1]} cables, got {cables_per_segment}")
    means = arr.reshape(len(arr), -1, n).mean(axis=2)  # (N, m)
    return np.diff(means, axis=1, prepend=0.0)


@dataclass(frozen=True)
class _Taut:
    """The tautness constraint of :func:`_solve_from`: residual ``max(margin - taut_margins, 0)``
    ``(M, m)`` mm (zero where it holds), its Jacobian the rows of the linear margins where active."""

    cables_per_segment: int
    margin: float

    def residual(self, model, d, rows):
        return np.maximum(self.margin - taut_margins(d, self.cables_per_segment), 0.0)

    def jacobian(self, model, d, rows):
        n = self.cables_per_segment
        m = d.shape[1] // n
        A = np.kron(np.eye(m) - np.eye(m, k=-1), np.full((1, n), 1.0 / n))  # (m, m n): taut_margins = d A^T
        active = self.residual(model, d, rows) > 0.0
        return np.where(active[:, :, None], -A[None], 0.0)

    def lift(self, d, limit: float):
        """Commands ``(M, m n)`` mm made taut: segment by segment from the base, every cable of a
        segment short of the margin pulled by what it lacks (clipped to the rail ``limit`` mm)."""
        out = np.array(d, dtype=float)
        n = self.cables_per_segment
        for j in range(out.shape[1] // n):
            short = np.maximum(self.margin - taut_margins(out, n)[:, j], 0.0)
            out[:, j * n : (j + 1) * n] = np.minimum(out[:, j * n : (j + 1) * n] + short[:, None], limit)
        return out


def _grid_samples(model: KinematicModel) -> tuple[np.ndarray, np.ndarray, object]:
    """The model's commands and tips ``(M, n)``, ``(M, 3)`` mm on the finest canonical grid of at
    most :data:`MAX_SAMPLES` actions, and a k-d tree of the tips."""
    from scipy.spatial import cKDTree

    rails = model.rails
    grid = action_grid(rails.n_cables, coarse_step(rails.n_cables, rails.max_displacement, MAX_SAMPLES), rails.max_displacement)
    tips = np.asarray(model.forward(grid), dtype=float)
    return grid, tips, cKDTree(tips)


_CACHED = {}


def _samples(model: KinematicModel, build=_grid_samples):
    """``build(model)`` (default :func:`_grid_samples`), kept for models that can be hashed (frozen
    dataclasses: one grid per model)."""
    try:
        return _CACHED.setdefault(build, lru_cache(maxsize=8)(build))(model)
    except TypeError:  # a model that cannot be a cache key
        return build(model)


def _solve_from(model: KinematicModel, pts: np.ndarray, rows: np.ndarray, x: np.ndarray, weights, tol: float,
                iterations: int = STAGE_ITERATIONS, objective=_Pull(), constraint=None) -> SolveResult:
    """Each start ``x`` ``(M, n)`` for target ``pts[rows]`` on its own: polished onto the target
    (to ``POLISH_FRACTION * tol`` mm), then through the weights, each stage polished again and
    kept only where it still reaches the target (within ``tol`` mm) with a better ``objective``
    value (:class:`_Pull`: less pull; :class:`_Direction`: a smaller angle), or comes closer to a
    target not yet reached. ``constraint`` (:class:`_Taut`): residual rows appended to the tip's
    in every polish and stage, so that reaching the target means meeting it too (the residual and
    error returned include them)."""
    limit = model.rails.max_displacement

    def clip(d):
        return np.clip(d, 0.0, limit)

    def tip_residual(d, idx):
        r = np.asarray(model.forward(d)) - pts[rows[idx]]
        return r if constraint is None else np.concatenate([r, constraint.residual(model, d, rows[idx])], axis=1)

    def tip_jacobian(d, idx):
        J = np.asarray(model.jacobian(d))
        return J if constraint is None else np.concatenate([J, constraint.jacobian(model, d, rows[idx])], axis=1)

    def polish(d):
        return solve(tip_residual, d[:, None, :], jacobian=tip_jacobian, project=clip, step=box_step(0.0, limit),
                     max_iterations=iterations, tolerance=POLISH_FRACTION * tol, tries=POLISH_TRIES)

    best = polish(x)
    for w in weights:
        root = np.sqrt(w)

        def residual(d, idx, root=root):
            return np.concatenate([tip_residual(d, idx), root * objective.residual(model, d, rows[idx])], axis=1)

        def jacobian(d, idx, root=root):
            return np.concatenate([tip_jacobian(d, idx), root * objective.jacobian(model, d, rows[idx])], axis=1)

        moved = solve(residual, best.solution[:, None, :], jacobian=jacobian, project=clip, step=box_step(0.0, limit),
                      max_iterations=iterations, tries=PULL_TRIES).solution
        trial = polish(moved)
        reached = best.error <= tol
        better = objective.value(model, trial.solution, rows) < objective.value(model, best.solution, rows)
        keep = np.where(reached, (trial.error <= tol) & better, trial.error < best.error)
        best = SolveResult(*(np.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)
                             for a, b in zip((best.solution, best.residual, best.error, best.converged, best.iterations, best.start),
                                             (trial.solution, trial.residual, trial.error, trial.converged,
                                              trial.iterations + best.iterations, trial.start))))
    return best


def pull_starts(actions, tips, targets, count: int, *, tree=None) -> np.ndarray:
    """Starts ``(N, count, n)`` mm for :func:`least_pull` from samples of a map (``actions``
    ``(M, n)`` mm, their ``tips`` ``(M, 3)`` mm): per target ``(N, 3)`` mm the command whose tip is
    nearest, then the ``count - 1`` of least total pull among the :data:`NEIGHBOURS` nearest.
    ``tree``: a ``scipy.spatial.cKDTree`` of ``tips`` already built.

    Examples
    --------
    >>> pull_starts([[0, 0, 1.0], [2, 0, 0], [1, 1, 1]], [[0, 0, 1.0], [0, 0, 2], [0, 0, 3]], [[0, 0, 2.1]], 2).tolist()
    [[[2.0, 0.0, 0.0], [0.0, 0.0, 1.0]]]
    """
    from scipy.spatial import cKDTree

    actions, tips = np.asarray(actions, dtype=float), np.asarray(tips, dtype=float)
    pts = np.atleast_2d(np.asarray(targets, dtype=float))
    if int(count) != count or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count}")
    k = min(NEIGHBOURS, len(tips))
    _, idx = (tree if tree is not None else cKDTree(tips)).query(pts, k=k)
    cand = actions[np.asarray(idx).reshape(len(pts), k)]  # (N, k, n), nearest first
    cheapest = np.argsort(cand.sum(axis=2), axis=1, kind="stable")[:, : count - 1]
    return np.concatenate([cand[:, :1], np.take_along_axis(cand, cheapest[:, :, None], axis=1)], axis=1)[:, :count]


def _checked_targets(targets) -> np.ndarray:
    """``(N, 3)`` mm targets, refused (naming the row) unless finite."""
    pts, _ = as_batch(targets, 3, "targets (mm)")
    if not np.isfinite(pts).all():
        row = int(np.argwhere(~np.isfinite(pts))[0][0])
        raise WorkspaceError(f"target row {row}: {pts[row].tolist()} is not finite")
    return pts


def _given_starts(starts, N: int, n: int) -> np.ndarray:
    """Starts ``(N, S, n)`` mm given by the caller, checked."""
    x0 = np.asarray(starts, dtype=float)
    if x0.ndim != 3 or x0.shape[0] != N or x0.shape[2] != n or x0.shape[1] < 1:
        raise ValueError(f"starts must be an integer or ({N}, S, {n}) mm, got shape {x0.shape}")
    return x0


def _resolve(model: KinematicModel, pts: np.ndarray, x0: np.ndarray, objective, *, tol: float, on_miss: str, weights,
             iterations: int, rescue=None, constraint=None, projected: bool = False) -> SolveResult:
    """The search of :func:`least_pull`, :func:`least_taut_pull` and :func:`least_angle` from
    starts ``x0`` ``(N, S, n)``: the best ``objective`` value among the starts that reach their
    target (meeting ``constraint`` too), else the nearest tip (raised or projected per
    ``on_miss``). ``rescue(rows) -> (R, n)``: one more start for each target no start reached,
    before that. ``projected``: the targets are nearest tips already, projected no further."""
    if on_miss not in ("raise", "project"):
        raise ValueError(f"on_miss must be 'raise' or 'project', got {on_miss!r}")
    N, S, n = x0.shape
    rows = np.repeat(np.arange(N), S)
    found = _solve_from(model, pts, rows, x0.reshape(N * S, n), weights, tol=tol, iterations=iterations, objective=objective,
                        constraint=constraint)
    missed = np.flatnonzero((found.error.reshape(N, S) > tol).all(axis=1))
    if rescue is not None and missed.size:
        # The rescue start replaces the start nearest to no avail of each target missed.
        x0 = x0.copy()
        x0[missed, 0] = rescue(missed)
        again = _solve_from(model, pts, missed, x0[missed, 0], weights, tol=tol, iterations=iterations, objective=objective,
                            constraint=constraint)
        for field in ("solution", "residual", "error", "converged", "iterations"):
            getattr(found, field)[missed * S] = getattr(again, field)
    err = found.error.reshape(N, S)
    value = objective.value(model, found.solution, rows).reshape(N, S)
    ok = err <= tol
    # The best value among the starts that reach the target; where none does, the nearest tip.
    best = np.where(ok.any(axis=1), np.argmin(np.where(ok, value, np.inf), axis=1), np.argmin(err, axis=1))
    pick = np.arange(N) * S + best
    solution, error = found.solution[pick], err[np.arange(N), best]
    residual, iterations_kept = found.residual[pick][:, :3], found.iterations[pick]
    bad = error > tol
    if bad.any() and not projected:
        row = int(np.argmax(bad))
        if on_miss == "raise":
            which = "the commands on the rails" if constraint is None else "the taut commands on the rails"
            raise WorkspaceError(f"target row {row} {pts[row].round(3).tolist()} is {error[row]:.3f} mm from every tip "
                                 f"{which} reach (tolerance {tol:g} mm)")
        # The nearest tips found are reachable: their best commands, from the same starts and the command found.
        # With a constraint, the command found made to meet it first (its tip then has such a command).
        near = solution[bad] if constraint is None else constraint.lift(solution[bad], model.rails.max_displacement)
        nearest = np.asarray(model.forward(near), dtype=float).reshape(-1, 3)
        again = _resolve(model, nearest, np.concatenate([near[:, None, :], x0[bad]], axis=1),
                         objective.subset(np.flatnonzero(bad)), tol=max(tol, 1e-6), on_miss="project", weights=weights,
                         iterations=iterations, constraint=constraint, projected=True)
        solution[bad], iterations_kept[bad] = again.solution, again.iterations
        residual[bad] = np.asarray(model.forward(again.solution)).reshape(-1, 3) - pts[bad]
        error[bad] = np.linalg.norm(residual[bad], axis=1)
    return SolveResult(solution, residual, error, error <= tol, iterations_kept, best)


def least_pull(model: KinematicModel, targets, *, tol: float = 1e-3, on_miss: str = "raise", starts=16,
               weights=PULL_WEIGHTS, iterations: int = STAGE_ITERATIONS) -> SolveResult:
    """The commands of least total pull on ``model``'s rails whose tips are ``targets`` ``(N, 3)`` mm.

    ``model``: anything with ``rails``, ``forward`` and ``jacobian`` (a kinematic model, a learned
    model). ``starts``: an integer ``S``, the :func:`pull_starts` of the model's tips on the finest
    canonical grid of at most :data:`MAX_SAMPLES` actions, or the starts ``(N, S, n)`` mm
    themselves. ``iterations``: Gauss-Newton steps per weight and for each polish. A target no
    start reaches within ``tol`` mm raises :class:`WorkspaceError` naming its row
    (``on_miss="raise"``) or is replaced by the nearest tip found (``on_miss="project"``), whose
    least-pull commands are returned. Returns a :class:`~tendonlab.kinematics.solver.SolveResult`:
    ``solution`` ``(N, n)`` mm, ``residual`` (tip minus target, mm), ``error``, ``converged``
    (``error <= tol``), ``start`` (the winning start).

    Examples
    --------
    >>> from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
    >>> model = PiecewiseConstantCurvature()
    >>> target = model.forward([4.0, 0.0, 1.0, 6.0, 0.0, 2.0])
    >>> found = least_pull(model, target[None, :])
    >>> bool(found.error[0] < 1e-6 and found.solution.sum() <= 13.0)
    True
    """
    pts = _checked_targets(targets)
    if np.ndim(starts) == 0:
        actions, tips, tree = _samples(model)
        x0 = pull_starts(actions, tips, pts, starts, tree=tree)
    else:
        x0 = _given_starts(starts, len(pts), model.rails.n_cables)
    return _resolve(model, pts, x0, _Pull(), tol=tol, on_miss=on_miss, weights=weights, iterations=iterations)


def _taut_grid(model: KinematicModel) -> tuple[np.ndarray, np.ndarray]:
    """The grid commands of :func:`_samples` and their tips, with the margins of every segment
    ``(M, m)`` mm (:func:`taut_margins`) beside the commands: ``(M, n + m)``."""
    actions, tips, _ = _samples(model)
    return np.hstack([actions, taut_margins(actions, model.cables_per_segment)]), tips


def least_taut_pull(model: KinematicModel, targets, *, margin: float = 0.0, cables_per_segment: int | None = None,
                    tol: float = 1e-3, on_miss: str = "raise", starts=16, weights=PULL_WEIGHTS,
                    iterations: int = STAGE_ITERATIONS) -> SolveResult:
    """The commands of least total pull on ``model``'s rails whose tips are ``targets`` ``(N, 3)``
    mm and whose cables are all taut, every segment compressed by at least ``margin`` mm
    (:func:`taut_margins` ``>= margin``; ``margin=0``: ``slack(d) == 0``, the least pull of a robot
    run with its cables just taut).

    ``cables_per_segment``: the segment layout of the command (default ``model.cables_per_segment``,
    a :class:`~tendonlab.kinematics.PiecewiseConstantCurvature`; give it for a learned model).
    ``starts``: an integer ``S``, the :func:`pull_starts` of the finest canonical grid of at most
    :data:`MAX_SAMPLES` actions (half among its taut commands, half among all), or the starts
    ``(N, S, n)`` mm themselves (they need not be taut). The search is :func:`least_pull`'s with the tautness held
    as a one-sided penalty in every stage and polish; a target that no taut command reaches
    within ``tol`` mm raises :class:`WorkspaceError` naming its row (``on_miss="raise"``) or gets
    the taut commands of the nearest tip found (``on_miss="project"``). Returns a
    :class:`~tendonlab.kinematics.solver.SolveResult` as :func:`least_pull`'s.

    Examples
    --------
    >>> from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
    >>> model = PiecewiseConstantCurvature()
    >>> target = model.forward([[4.0, 0.0, 1.0, 6.0, 0.0, 2.0]])
    >>> found = least_taut_pull(model, target)
    >>> bool(found.error[0] < 1e-6), float(model.slack(found.solution).max())
    (True, 0.0)
    """
    if not (np.isfinite(margin) and margin >= 0.0):
        raise ValueError(f"margin must be finite mm >= 0, got {margin}")
    if cables_per_segment is None:
        cables_per_segment = getattr(model, "cables_per_segment", None)
        if cables_per_segment is None:
            raise ValueError(f"cables_per_segment: {type(model).__name__} has none; give the robot's segment layout")
    pts = _checked_targets(targets)
    n = model.rails.n_cables
    taut_margins(np.zeros((1, n)), cables_per_segment)  # checks the layout
    # The constraint aims above the margin by the polish's tolerance, so that what the polish
    # leaves of it still keeps every cable taut.
    constraint = _Taut(int(cables_per_segment), float(margin) + POLISH_FRACTION * tol)
    if np.ndim(starts) == 0:
        samples, tips = _samples(model, _taut_grid)
        taut = (samples[:, n:] >= margin).all(axis=1)
        if not taut.any():
            raise WorkspaceError(f"margin {margin:g} mm: no command of the grid keeps every segment compressed that much")
        # Half the starts among the taut commands, half among all (the penalty brings them taut).
        actions, all_tips, tree = _samples(model)
        x0 = np.concatenate([pull_starts(samples[taut, :n], tips[taut], pts, starts - starts // 2),
                             pull_starts(actions, all_tips, pts, starts // 2, tree=tree)], axis=1) if starts > 1 else \
            pull_starts(samples[taut, :n], tips[taut], pts, starts)
    else:
        x0 = _given_starts(starts, len(pts), n)
    return _resolve(model, pts, x0, _Pull(), tol=tol, on_miss=on_miss, weights=weights, iterations=iterations,
                    constraint=constraint)


@dataclass(frozen=True)
class DirectionResult(SolveResult):
    """:class:`~tendonlab.kinematics.solver.SolveResult` of :func:`least_angle`, plus ``angle``
    ``(N,)`` rad: the angle between the tip tangent of ``solution`` and the desired direction.

    Examples
    --------
    >>> from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
    >>> found = least_angle(PiecewiseConstantCurvature(), [[0.0, 0.0, 110.0]], [1.0, 0.0, 0.0])
    >>> type(found).__name__, found.angle.round(6).tolist()   # only the zero command reaches 110 mm
    ('DirectionResult', [1.570796])
    """

    angle: np.ndarray


def _unit_directions(directions, N: int) -> np.ndarray:
    """``(N, 3)`` unit vectors of one ``(3,)`` or ``(N, 3)`` directions, refused unless finite and non-zero."""
    u = np.asarray(directions, dtype=float)
    u = np.broadcast_to(u, (N, 3)) if u.shape == (3,) else u
    if u.shape != (N, 3):
        raise ValueError(f"directions: expected one (3,) or ({N}, 3) unit vectors, got shape {np.shape(directions)}")
    norm = np.linalg.norm(u, axis=1)
    bad = ~np.isfinite(norm) | (norm < 1e-12)
    if bad.any():
        row = int(np.argmax(bad))
        raise ValueError(f"directions row {row}: {u[row].tolist()} is not a direction (finite, non-zero)")
    return u / norm[:, None]


def _direction_grid(model: KinematicModel) -> tuple[np.ndarray, np.ndarray, object]:
    """The grid commands of :func:`_samples`, their tips and tangents ``(M, 3)`` each, and a k-d tree
    of ``(tip, DIRECTION_SCALE_MM tangent)``."""
    from scipy.spatial import cKDTree

    actions, tips, _ = _samples(model)
    tangents = tip_tangent(model, actions)
    return actions, np.hstack([tips, tangents]), cKDTree(np.hstack([tips, DIRECTION_SCALE_MM * tangents]))



def direction_starts(actions, tips, tangents, targets, directions, count: int, *, tree=None) -> np.ndarray:
    """Starts ``(N, count, n)`` mm for :func:`least_angle` from samples of a map (``actions``
    ``(M, n)`` mm, their ``tips`` ``(M, 3)`` mm and unit tip ``tangents`` ``(M, 3)``): per target
    ``(N, 3)`` mm and unit direction ``(N, 3)`` the ``count`` samples nearest in
    ``(tip, DIRECTION_SCALE_MM tangent)``, nearest first. ``tree``: a ``scipy.spatial.cKDTree`` of
    those points already built.

    Examples
    --------
    >>> direction_starts([[1.0, 0, 0], [0, 2.0, 0]], [[0, 0, 9.0], [0, 0, 9.0]], [[1.0, 0, 0], [0, 0, 1.0]],
    ...                  [[0, 0, 9.0]], [[0, 0, 1.0]], 1).tolist()
    [[[0.0, 2.0, 0.0]]]
    """
    from scipy.spatial import cKDTree

    if int(count) != count or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count}")
    actions = np.asarray(actions, dtype=float)
    pts = np.atleast_2d(np.asarray(targets, dtype=float))
    u = np.atleast_2d(np.asarray(directions, dtype=float))
    if tree is None:
        tree = cKDTree(np.hstack([np.asarray(tips, dtype=float), DIRECTION_SCALE_MM * np.asarray(tangents, dtype=float)]))
    k = min(int(count), len(actions))
    _, idx = tree.query(np.hstack([pts, DIRECTION_SCALE_MM * u]), k=k)
    return actions[np.asarray(idx).reshape(len(pts), k)]


def least_angle(model: KinematicModel, targets, directions, *, tol: float = 1e-3, on_miss: str = "raise", starts=32,
                weights=DIRECTION_WEIGHTS, iterations: int = STAGE_ITERATIONS) -> DirectionResult:
    """The commands on ``model``'s rails whose tips are ``targets`` ``(N, 3)`` mm with the tip
    tangent closest in angle to ``directions`` (unit vectors in the base frame, ``(N, 3)`` or one
    ``(3,)`` for all; normalised here).

    The position is the constraint (met within ``tol`` mm, else :class:`WorkspaceError` naming the
    row, or with ``on_miss="project"`` the nearest tip found), the angle the objective: a direction
    the robot can take at that position is met (to about 1e-6 rad), any other as closely as the
    rails allow. ``model``: anything with ``rails``, ``forward``, ``jacobian`` and ``pose`` (the
    tangent is the third column of its rotation). ``starts``: an integer ``S``, the
    :func:`direction_starts` on the finest canonical grid of at most :data:`MAX_SAMPLES` actions,
    or the starts ``(N, S, n)`` mm themselves. Returns a :class:`DirectionResult` (``angle`` rad).

    Examples
    --------
    >>> from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
    >>> model = PiecewiseConstantCurvature()
    >>> d = [[4.0, 0.0, 1.0, 6.0, 0.0, 2.0]]
    >>> found = least_angle(model, model.forward(d), tip_tangent(model, d))   # a pose the robot has
    >>> bool(found.error[0] < 1e-6 and found.angle[0] < 1e-6)
    True
    """
    pts = _checked_targets(targets)
    u = _unit_directions(directions, len(pts))
    if np.ndim(starts) == 0:
        actions, samples, tree = _samples(model, _direction_grid)
        x0 = direction_starts(actions, samples[:, :3], samples[:, 3:], pts, u, starts, tree=tree)
    else:
        x0 = _given_starts(starts, len(pts), model.rails.n_cables)
    found = _resolve(model, pts, x0, _Direction(u), tol=tol, on_miss=on_miss, weights=weights, iterations=iterations,
                     rescue=lambda rows: least_pull(model, pts[rows], tol=tol, on_miss="project").solution)
    return DirectionResult(*(getattr(found, f) for f in ("solution", "residual", "error", "converged", "iterations", "start")),
                           angle=tip_angle(model, found.solution, u))


def feasible_alternatives(model: KinematicModel, targets, rng: np.random.Generator | int, count: int = 16,
                          *, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Other commands that reach ``targets`` ``(N, 3)`` mm: the solver on the tip alone from
    ``count`` uniformly random starts on the rails per target.

    Returns ``(commands (N, count, n) mm, reached (N, count) bool)``: ``reached`` where the tip
    is within ``tol`` mm of the target (the others found no way there from their start).

    Examples
    --------
    >>> from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
    >>> model = PiecewiseConstantCurvature()
    >>> d, ok = feasible_alternatives(model, model.forward([[4.0, 0, 1, 6, 0, 2]]), 0, count=4)
    >>> d.shape, ok.shape
    ((1, 4, 6), (1, 4))
    """
    pts, _ = as_batch(targets, 3, "targets (mm)")
    rng = np.random.default_rng(rng)
    rails = model.rails
    x0 = rng.uniform(0.0, rails.max_displacement, (len(pts) * count, rails.n_cables))
    found = _solve_from(model, pts, np.repeat(np.arange(len(pts)), count), x0, weights=(), tol=tol)
    return found.solution.reshape(len(pts), count, -1), (found.error <= tol).reshape(len(pts), count)
