"""One batch-first damped Gauss-Newton solver: backtracking line search, projection, multi-start.

Every search in the library that drives a residual to zero (mm, a tip minus its target) from
several starts uses :func:`solve`: the nearest reachable point of a model (in the 2-D bend) and of
a forward map (in canonical commands), the floor of a target over the rail box, and learned-model
refinement. Each problem ``i`` of a batch of ``N`` has ``S`` starts ``(N, S, m)``; every start is
improved by Gauss-Newton steps of ``m`` unknowns on ``k`` residuals, each step kept only if it
reduces ``|residual|``, else halved (:func:`backtrack`, the one backtracking loop of the
library); the start that ends closest wins.

Functions given to the solver see a batch of ``M`` candidates ``x`` ``(M, m)`` and ``rows``
``(M,)``, the index (``0 .. N-1``) of the problem each candidate belongs to (to look up its
target): ``residual(x, rows) -> (M, k)``, ``jacobian(x, rows) -> (M, k, m)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["SolveResult", "backtrack", "box_step", "damped_step", "forward_differences", "solve"]

#: ``f(x (M, m), rows (M,)) -> (M, ...)``: a residual or Jacobian of a batch of candidates.
BatchFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SolveResult:
    """What :func:`solve` found for each of ``N`` problems (from its best start).

    ``solution`` ``(N, m)``; ``residual`` ``(N, k)`` there (mm for a tip); ``error`` ``(N,)`` its
    norm; ``converged`` ``(N,)`` bool, ``error <= tolerance``; ``iterations`` ``(N,)`` int, the
    Gauss-Newton steps kept from that start; ``start`` ``(N,)`` int, which start won (``S + j``
    for restart ``j``).

    Examples
    --------
    >>> result = solve(lambda x, rows: x - 1.0, np.zeros((2, 1, 3)), tolerance=1e-9)
    >>> result.solution.round(6).tolist(), result.converged.tolist(), result.error.shape
    ([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]], [True, True], (2,))
    """

    solution: np.ndarray
    residual: np.ndarray
    error: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    start: np.ndarray


def backtrack(x: np.ndarray, step: np.ndarray, accept, *, project=None, tries: int = 12, full: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Backtracking line search from ``x`` ``(M, m)`` along ``step`` ``(M, m)``.

    Tries ``x + a step`` for ``a = 1, 1/2, 1/4, ...`` (``tries`` points in all), each through
    ``project`` if given, and keeps per row the first that ``accept(trial (K, m), idx (K,)) ->
    (K,) bool`` takes (``idx``: the rows of ``x`` they are for). ``full`` ``(M, m)``: the point of
    the full step when it is known exactly (``x + (full - x)`` can differ from it in the last bit,
    enough to cross a bound ``full`` respects); it is the first trial. Returns the new points
    ``(M, m)`` (rows never accepted keep ``x``) and which rows moved ``(M,)`` bool.

    Examples
    --------
    >>> x = np.array([[4.0], [1.0]])
    >>> new, moved = backtrack(x, -x, lambda trial, idx: np.abs(trial[:, 0]) < np.abs(x[idx, 0]) - 0.5)
    >>> new.ravel().tolist(), moved.tolist()
    ([0.0, 0.0], [True, True])
    """
    open_ = np.arange(len(x))
    out = None
    alpha = 1.0
    for _ in range(tries):
        if out is None:  # the full step, for every row
            trial = x + step if full is None else full
        else:
            trial = x[open_] + alpha * step[open_]
        if project is not None:
            trial = project(trial)
        ok = np.asarray(accept(trial, open_), dtype=bool)
        if out is None:
            if ok.all():
                return (trial.copy() if trial is full else trial), ok
            out = x.copy()
        out[open_[ok]] = trial[ok]
        open_ = open_[~ok]
        if not open_.size:
            break
        alpha *= 0.5
    moved = np.ones(len(x), dtype=bool)
    moved[open_] = False
    return out, moved


def damped_step(r: np.ndarray, J: np.ndarray, damping: float) -> np.ndarray:
    """The damped Gauss-Newton step ``-(J^T J + damping I)^-1 J^T r``, ``(M, m)``.

    ``r`` ``(M, k)``, ``J`` ``(M, k, m)``; ``damping`` in the squared units of ``J``.

    Examples
    --------
    >>> r = np.array([[1.0, -2.0]])
    >>> damped_step(r, np.eye(2)[None], 0.0)
    array([[-1.,  2.]])
    """
    Jt = J.transpose(0, 2, 1)
    JtJ = Jt @ J + damping * np.eye(J.shape[2])
    return -np.linalg.solve(JtJ, Jt @ r[:, :, None])[..., 0]


def box_step(lower, upper, damping: float = 1e-9):
    """A ``step`` for :func:`solve` on the box ``lower <= x <= upper`` (scalars or ``(m,)``).

    A damped Gauss-Newton step on the free unknowns: one on a bound whose gradient ``J^T r``
    points out of the box stays there (its Jacobian column is zeroed; with ``damping > 0`` on the
    diagonal its row reads ``damping * dx = 0``). Use with ``project`` clipping to the box.

    Examples
    --------
    >>> step = box_step(0.0, 10.0)
    >>> x = np.array([[0.0, 5.0]])
    >>> r = x - np.array([[-1.0, 2.0]])
    >>> step(x, r, np.eye(2)[None], np.array([0])).round(6)
    array([[0., 2.]])
    """

    def step(x, r, J, rows):
        g = np.einsum("nkm,nk->nm", J, r)
        fixed = ((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0))
        return x + damped_step(r, J * ~fixed[:, None, :], damping)

    return step


def forward_differences(residual: BatchFunction, x: np.ndarray, rows: np.ndarray, r: np.ndarray, *, h: float, project=None, upper=None) -> np.ndarray:
    """One-sided finite-difference Jacobian ``(M, k, m)`` of ``residual`` at ``x`` ``(M, m)``.

    ``r`` ``(M, k)``: the residual at ``x``. Each unknown moves by ``+h``, or by ``-h`` where
    ``x + h`` would pass ``upper`` (scalar or ``(m,)``); the moved point goes through
    ``project`` so the residual is only evaluated at feasible points.

    Examples
    --------
    >>> f = lambda x, rows: x ** 2
    >>> x = np.array([[1.0, 2.0]])
    >>> forward_differences(f, x, np.array([0]), f(x, None), h=1e-6).round(4)
    array([[[2., 0.],
            [0., 4.]]])
    """
    M, m = x.shape
    top = None if upper is None else np.broadcast_to(np.asarray(upper, dtype=float), (m,))
    J = np.empty((M, r.shape[1], m))
    for j in range(m):
        sign = np.ones(M) if top is None else np.where(x[:, j] + h <= top[j], 1.0, -1.0)
        moved = x.copy()
        moved[:, j] += sign * h
        if project is not None:
            moved = project(moved)
        J[:, :, j] = (residual(moved, rows) - r) / (sign[:, None] * h)
    return J


def _norms(r: np.ndarray) -> np.ndarray:
    """``(M,)`` Euclidean norms of the rows of ``r`` ``(M, k)``: ``np.linalg.norm(r, axis=1)``
    to the bit, without its dispatch (the solver calls it on every trial)."""
    return np.sqrt(np.add.reduce(r * r, axis=1))


def _keep_better(evaluate, x, r, step, full, rows, bar, project, tries):
    """:func:`backtrack` from ``x`` (residual ``r``) keeping trials whose error is below ``bar``
    ``(M,)``; ``evaluate(x, rows) -> (residual, Jacobian or None)``. Returns the new points, which
    moved, and their residuals, errors and Jacobians (None when ``evaluate`` gives none).

    The full step is tried here for every row (mostly it is kept, and nothing else is needed);
    the rows it does not improve go on to :func:`backtrack` from the half step, which tries the
    same points as a line search from the full step would (halving is exact)."""
    trial = x + step if full is None else full.copy()
    if project is not None:
        trial = project(trial)
    rt, Jt = evaluate(trial, rows)
    et = _norms(rt)
    ok = et < bar
    if ok.all():
        return trial, ok, rt, et, Jt
    if tries == 1:
        return np.where(ok[:, None], trial, x), ok, rt, et, Jt
    # The rows that failed are overwritten where the backtracking finds a better point.
    kept_r, kept_e, kept_J = rt.copy(), et.copy(), (None if Jt is None else Jt.copy())

    def accept(t, idx):
        rb, Jb = evaluate(t, rows[fail[idx]])
        eb = _norms(rb)
        good = eb < bar[fail[idx]]
        kept_r[fail[idx[good]]], kept_e[fail[idx[good]]] = rb[good], eb[good]
        if Jb is not None:
            kept_J[fail[idx[good]]] = Jb[good]
        return good

    fail = np.flatnonzero(~ok)
    new, moved = trial, ok.copy()
    back, moved_back = backtrack(x[fail], 0.5 * step[fail], accept, project=project, tries=tries - 1)
    new[fail] = back
    moved[fail] = moved_back
    return new, moved, kept_r, kept_e, kept_J


def solve(
    residual: BatchFunction,
    starts,
    *,
    jacobian: BatchFunction | None = None,
    project=None,
    step=None,
    damping: float = 1e-9,
    max_iterations: int = 50,
    tolerance: float = 0.0,
    tries: int = 12,
    min_decrease: float = 0.0,
    fd_step: float = 1e-6,
    upper=None,
    restarts=None,
    restart_above: float = np.inf,
    with_jacobian: bool = False,
) -> SolveResult:
    """Damped Gauss-Newton from ``starts`` ``(N, S, m)``, keeping the best start of each problem.

    ``residual(x, rows) -> (M, k)``; ``jacobian(x, rows) -> (M, k, m)``, or None for
    :func:`forward_differences` (step ``fd_step``, backwards where ``x`` would pass ``upper``).
    ``project(x (M, m)) -> (M, m)`` keeps points feasible (starts and every trial go through it).
    ``step(x, r, J, rows) -> (M, m)``: where a full step lands (default ``x +``
    :func:`damped_step` with ``damping``). The solver backtracks from it (``tries`` points,
    halving) and keeps a trial only if its error is below the current one by more than
    ``min_decrease``. A start stops when its error is at most ``tolerance`` (converged), when no
    trial is kept (a minimum to working precision), or after ``max_iterations`` steps.

    ``restarts(problems (R,)) -> (R, S2, m)``: more starts for the problems whose best error is
    above ``restart_above``, solved the same way; a restart wins only if strictly better.

    ``with_jacobian=True``: ``residual(x, rows)`` gives the residual and its Jacobian together,
    ``((M, k), (M, k, m))`` (one pass through a network gives both for little more than the
    residual); the Jacobian of every kept point is reused for its next step, so ``jacobian`` must
    be None. The iterates are the same as with a separate ``jacobian`` giving the same values.


    Examples
    --------
    >>> result = solve(lambda x, rows: x - 1.0, np.zeros((2, 1, 3)),
    ...                jacobian=lambda x, rows: np.broadcast_to(np.eye(3), (len(x), 3, 3)), tolerance=1e-9)
    >>> result.solution.round(6).tolist(), result.converged.tolist()
    ([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]], [True, True])
    """
    starts = np.asarray(starts, dtype=float)
    if starts.ndim != 3 or 0 in starts.shape:
        raise ValueError(f"starts must be (N, S, m) with N, S, m >= 1, got shape {starts.shape}")
    for name, value, low in (("damping", damping, 0.0), ("tolerance", tolerance, 0.0), ("min_decrease", min_decrease, 0.0)):
        if not value >= low:
            raise ValueError(f"{name} must be >= {low:g}, got {value}")
    for name, value, low in (("tries", tries, 1), ("max_iterations", max_iterations, 0)):
        if int(value) != value or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value}")
    if not fd_step > 0:
        raise ValueError(f"fd_step must be > 0, got {fd_step}")
    if with_jacobian and jacobian is not None:
        raise ValueError("with_jacobian=True: the residual gives the Jacobian; pass jacobian=None")
    N, S, m = starts.shape

    def evaluate(x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        if with_jacobian:
            r, J = residual(x, rows)
            return np.asarray(r, dtype=float), np.asarray(J, dtype=float)
        return np.asarray(residual(x, rows), dtype=float), None

    def descend(x: np.ndarray, rows: np.ndarray):
        """Improve every start ``x`` ``(M, m)`` (problem ``rows``); returns x, r, error, steps."""
        if project is not None:
            x = project(x)
        r, Jx = evaluate(x, rows)
        r = r.copy()
        Jx = None if Jx is None else Jx.copy()
        err = _norms(r)
        steps = np.zeros(len(x), dtype=int)
        live = np.flatnonzero(err > tolerance)
        owned = True  # x, r and Jx are this function's to write into
        for _ in range(int(max_iterations)):
            if not live.size:
                break
            every = live.size == len(x)  # no start has stopped: work on the arrays themselves
            xl, rl, pl = (x, r, rows) if every else (x[live], r[live], rows[live])
            if Jx is not None:
                J = Jx if every else Jx[live]
            elif jacobian is not None:
                J = np.asarray(jacobian(xl, pl), dtype=float)
            else:
                J = forward_differences(residual, xl, pl, rl, h=fd_step, project=project, upper=upper)
            if step is None:
                full, dx = None, damped_step(rl, J, damping)
            else:
                full = np.asarray(step(xl, rl, J, pl), dtype=float)
                dx = full - xl
            bar = (err if every else err[live]) - min_decrease
            new, moved, kept_r, kept_e, kept_J = _keep_better(evaluate, xl, rl, dx, full, pl, bar, project, tries)
            if every and moved.all():  # every start took a step: the new arrays are the state
                x, r, err = new, kept_r, kept_e
                if Jx is not None and kept_J is not None:
                    Jx = kept_J
                owned = False  # r and Jx may be the residual function's own arrays now
                steps += 1
                live = np.flatnonzero(err > tolerance)
                continue
            if not owned:
                r, Jx, owned = r.copy(), (None if Jx is None else Jx.copy()), True
            rows_moved = live[moved]
            x[rows_moved], r[rows_moved], err[rows_moved] = new[moved], kept_r[moved], kept_e[moved]
            if Jx is not None and kept_J is not None:
                Jx[rows_moved] = kept_J[moved]
            steps[rows_moved] += 1
            live = rows_moved[err[rows_moved] > tolerance]
        return x, r, err, steps

    x, r, err, steps = descend(starts.reshape(N * S, m).copy(), np.repeat(np.arange(N), S))
    best = np.argmin(err.reshape(N, S), axis=1)
    pick = np.arange(N) * S + best
    solution, res, error, iterations, start = x[pick], r[pick], err[pick], steps[pick], best
    again = np.flatnonzero(error > restart_above) if restarts is not None else np.empty(0, dtype=int)
    if again.size:
        extra = np.asarray(restarts(again), dtype=float)
        if extra.ndim != 3 or extra.shape[0] != len(again) or extra.shape[2] != m:
            raise ValueError(f"restarts must give ({len(again)}, S, {m}) starts, got shape {extra.shape}")
        S2 = extra.shape[1]
        x2, r2, e2, s2 = descend(extra.reshape(-1, m).copy(), np.repeat(again, S2))
        best2 = np.argmin(e2.reshape(len(again), S2), axis=1)
        pick2 = np.arange(len(again)) * S2 + best2
        better = e2[pick2] < error[again]
        rows, p = again[better], pick2[better]
        solution[rows], res[rows], error[rows], iterations[rows] = x2[p], r2[p], e2[p], s2[p]
        start[rows] = S + best2[better]
    return SolveResult(solution, res, error, error <= tolerance, iterations, start)
