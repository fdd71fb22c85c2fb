"""Redundant actuation: with more than three cables a tip target leaves the command free in
``n - 3`` directions; a secondary objective picks one command.

The objective here is the **least total pull**: of all commands on the rails whose tip is the
target, the one with the smallest ``sum_i d_i`` (mm). :func:`least_pull` finds it with the one
solver (:func:`~tendonlab.kinematics.solver.solve`): box-bounded damped Gauss-Newton on the tip
residual extended by ``sqrt(w) sum_i d_i``, for decreasing weights ``w`` (:data:`PULL_WEIGHTS`),
then on the tip alone (the final polish moves the command by the least amount that removes the
remaining miss), from several starts: the commands of nearby tips of a coarse grid, those of
least pull first. The start that reaches the target (within ``tol``) with the least pull wins.

:func:`feasible_alternatives` gives other commands that reach the same tips (the solver on the
tip alone from random starts): what a check of the objective compares against.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from tendonlab.kinematics.base import KinematicModel, WorkspaceError, as_batch
from tendonlab.kinematics.grid import action_grid, coarse_step
from tendonlab.kinematics.solver import SolveResult, box_step, solve

__all__ = ["PULL_WEIGHTS", "feasible_alternatives", "least_pull", "pull_starts", "total_pull"]

#: Weights ``w`` (1/mm^0: mm^2 of tip miss per mm^2 of total pull) of the pull term, in turn.
PULL_WEIGHTS = (1e-2, 1e-4, 1e-6)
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


def _grid_samples(model: KinematicModel) -> tuple[np.ndarray, np.ndarray, object]:
    """The model's commands and tips ``(M, n)``, ``(M, 3)`` mm on the finest canonical grid of at
    most :data:`MAX_SAMPLES` actions, and a k-d tree of the tips."""
    from scipy.spatial import cKDTree

    rails = model.rails
    grid = action_grid(rails.n_cables, coarse_step(rails.n_cables, rails.max_displacement, MAX_SAMPLES), rails.max_displacement)
    tips = np.asarray(model.forward(grid), dtype=float)
    return grid, tips, cKDTree(tips)


_cached_samples = lru_cache(maxsize=8)(_grid_samples)


def _samples(model: KinematicModel) -> tuple[np.ndarray, np.ndarray, object]:
    """:func:`_grid_samples`, kept for models that can be hashed (frozen dataclasses: one grid per model)."""
    try:
        return _cached_samples(model)
    except TypeError:  # a model that cannot be a cache key
        return _grid_samples(model)


def _solve_from(model: KinematicModel, pts: np.ndarray, rows: np.ndarray, x: np.ndarray, weights, tol: float,
                iterations: int = STAGE_ITERATIONS) -> SolveResult:
    """Each start ``x`` ``(M, n)`` for target ``pts[rows]`` on its own: polished onto the target
    (to ``POLISH_FRACTION * tol`` mm), then through the weights, each stage polished again and
    kept only where it still reaches the target (within ``tol`` mm) with less pull, or comes
    closer to a target not yet reached."""
    limit = model.rails.max_displacement
    n = model.rails.n_cables

    def clip(d):
        return np.clip(d, 0.0, limit)

    def polish(d):
        return solve(lambda d, idx: np.asarray(model.forward(d)) - pts[rows[idx]], d[:, None, :],
                     jacobian=lambda d, idx: np.asarray(model.jacobian(d)), project=clip, step=box_step(0.0, limit),
                     max_iterations=iterations, tolerance=POLISH_FRACTION * tol, tries=POLISH_TRIES)

    best = polish(x)
    for w in weights:
        root = np.sqrt(w)

        def residual(d, idx, root=root):
            return np.concatenate([np.asarray(model.forward(d)) - pts[rows[idx]], root * d.sum(axis=1, keepdims=True)], axis=1)

        def jacobian(d, idx, root=root):
            return np.concatenate([np.asarray(model.jacobian(d)), np.full((len(d), 1, n), root)], axis=1)

        moved = solve(residual, best.solution[:, None, :], jacobian=jacobian, project=clip, step=box_step(0.0, limit),
                      max_iterations=iterations, tries=PULL_TRIES).solution
        trial = polish(moved)
        reached = best.error <= tol
        keep = np.where(reached, (trial.error <= tol) & (trial.solution.sum(axis=1) < best.solution.sum(axis=1)),
                        trial.error < best.error)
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
    if on_miss not in ("raise", "project"):
        raise ValueError(f"on_miss must be 'raise' or 'project', got {on_miss!r}")
    pts, _ = as_batch(targets, 3, "targets (mm)")
    if not np.isfinite(pts).all():
        row = int(np.argwhere(~np.isfinite(pts))[0][0])
        raise WorkspaceError(f"target row {row}: {pts[row].tolist()} is not finite")
    n = model.rails.n_cables
    if np.ndim(starts) == 0:
        actions, tips, tree = _samples(model)
        x0 = pull_starts(actions, tips, pts, starts, tree=tree)
    else:
        x0 = np.asarray(starts, dtype=float)
        if x0.ndim != 3 or x0.shape[0] != len(pts) or x0.shape[2] != n or x0.shape[1] < 1:
            raise ValueError(f"starts must be an integer or ({len(pts)}, S, {n}) mm, got shape {x0.shape}")
    N, S, _ = x0.shape
    found = _solve_from(model, pts, np.repeat(np.arange(N), S), x0.reshape(N * S, n), weights, tol=tol,
                        iterations=iterations)
    err = found.error.reshape(N, S)
    pull = found.solution.sum(axis=1).reshape(N, S)
    ok = err <= tol
    # The least pull among the starts that reach the target; where none does, the nearest tip.
    best = np.where(ok.any(axis=1), np.argmin(np.where(ok, pull, np.inf), axis=1), np.argmin(err, axis=1))
    pick = np.arange(N) * S + best
    solution, error = found.solution[pick], err[np.arange(N), best]
    residual, iterations_kept = found.residual[pick], found.iterations[pick]
    bad = error > tol
    if bad.any():
        row = int(np.argmax(bad))
        if on_miss == "raise":
            raise WorkspaceError(f"target row {row} {pts[row].round(3).tolist()} is {error[row]:.3f} mm from every tip "
                                 f"the commands on the rails reach (tolerance {tol:g} mm)")
        # The nearest tips found are reachable: their least pull, from the same starts and the command found.
        nearest = np.asarray(model.forward(solution[bad]), dtype=float).reshape(-1, 3)
        again = least_pull(model, nearest, tol=max(tol, 1e-6), on_miss="project", weights=weights, iterations=iterations,
                           starts=np.concatenate([solution[bad][:, None, :], x0[bad]], axis=1))
        solution[bad], iterations_kept[bad] = again.solution, again.iterations
        residual[bad] = np.asarray(model.forward(again.solution)).reshape(-1, 3) - pts[bad]
        error[bad] = np.linalg.norm(residual[bad], axis=1)
    return SolveResult(solution, residual, error, error <= tol, iterations_kept, best)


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
