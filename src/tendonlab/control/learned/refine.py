"""The refinement of a learned model's inverse (:meth:`SupervisedModel.inverse`): damped
Gauss-Newton steps on the forward model's predicted tip from the inverse network's command, with
restarts from the nearest training rows where it still misses by more than :data:`RESTART_MM`.

One algorithm, two ways to run it, with the same results (the tests check 1e-9 mm):

* :func:`refine_numpy`: the one solver, :func:`tendonlab.kinematics.solver.solve`, with the
  canonical step, on the whole batch at once (every model and robot);
* with the optional ``fast`` extra (numba) installed, for three cables and a forward network of one
  tanh layer (the default and ``fast`` presets), and by default for one target and small batches
  (:data:`~tendonlab.control.learned.memory.AUTO_ROWS`), the same steps compiled, row by row
  (:func:`tendonlab.control.learned._kernels.descend`): no numpy call per step, so one target
  costs tens of microseconds instead of about a millisecond. A row whose residual-memory lookup
  the k-d tree must decide (two training commands tie for the eighth nearest) goes to
  :func:`refine_numpy`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from tendonlab.control.learned.config import CONVERGED_MM, RESTART_MM
from tendonlab.control.learned.memory import NEIGHBOURS, use_compiled
from tendonlab.kinematics.canonical import canonical_step_rule, to_canonical
from tendonlab.kinematics.solver import solve

if TYPE_CHECKING:
    from tendonlab.control.learned.model import SupervisedModel

__all__ = ["compiled_applies", "refine", "refine_numpy"]

#: The compiled refinement's ``inv`` argument when the starts are given.
_NO_INVERSE = (False, np.zeros(0), np.zeros((0, 2), dtype=np.int64), np.zeros(3), np.ones(3))
#: The compiled refinement's ``first`` argument when no memory term at the starts is known.
_NO_FIRST = np.zeros((0, 3))
#: Damping of the canonical step (relative to the mean squared column norm), as canonical_step's default.
_DAMPING = 1e-3


def compiled_applies(model: "SupervisedModel", rows: int = 1) -> bool:
    """Whether :func:`refine` runs ``model``'s refinement of ``rows`` targets compiled: three
    cables, a forward network of one tanh layer, and the model's ``compiled``
    (:func:`~tendonlab.control.learned.memory.use_compiled`: True always, False never, None, the
    default, for at most :data:`~tendonlab.control.learned.memory.AUTO_ROWS` targets where numba
    is installed).

    Examples
    --------
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.control.learned.mlp import Normaliser
    >>> from tendonlab.control.learned.model import SupervisedModel
    >>> from tendonlab.rails import Rails
    >>> rng = np.random.default_rng(0)
    >>> model = SupervisedModel(inverse_layers=[(rng.normal(size=(3, 3)), np.zeros(3))],
    ...     forward_layers=[(rng.normal(size=(8, 3)), np.zeros(8)), (rng.normal(size=(3, 8)), np.zeros(3))],
    ...     config=TrainConfig(forward=NetConfig(depth=1, width=8)), tip_norm=Normaliser(np.zeros(3), np.ones(3)),
    ...     rails=Rails(), frame="base")
    >>> from tendonlab.control.learned.memory import AUTO_ROWS
    >>> compiled_applies(model, AUTO_ROWS + 1)  # a larger batch: the one solver in numpy
    False
    >>> model.compiled = False
    >>> compiled_applies(model)
    False
    """
    fwd = model._fwd
    return model.n_cables == 3 and len(fwd.layers) == 2 and fwd.activation == "tanh" and use_compiled(model.compiled, rows)


def refine(model: "SupervisedModel", p: np.ndarray, steps: int, d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Refined commands ``(N, n)`` mm and their residuals on the model (tip minus target, ``(N,
    3)`` mm) for targets ``p`` ``(N, 3)`` mm from the inverse network's commands ``d`` ``(N, n)``
    mm (None: computed here), ``steps`` Gauss-Newton steps per start: compiled where
    :func:`compiled_applies`, else :func:`refine_numpy`.

    Examples
    --------
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.control.learned.mlp import Normaliser
    >>> from tendonlab.control.learned.model import SupervisedModel
    >>> from tendonlab.rails import Rails
    >>> rng = np.random.default_rng(0)
    >>> model = SupervisedModel(inverse_layers=[(rng.normal(size=(3, 3)), np.zeros(3))],
    ...     forward_layers=[(rng.normal(size=(8, 3)), np.zeros(8)), (rng.normal(size=(3, 8)), np.zeros(3))],
    ...     config=TrainConfig(forward=NetConfig(depth=1, width=8)), tip_norm=Normaliser(np.zeros(3), np.ones(3)),
    ...     rails=Rails(), frame="base")
    >>> targets = model.forward(np.array([[0.0, 2.0, 5.0], [3.0, 0.0, 1.0]]))
    >>> d, residual = refine(model, targets, 3)
    >>> d.shape, bool(np.allclose(residual, model.forward(d) - targets, rtol=0, atol=1e-9))
    ((2, 3), True)
    """
    args = _kernel_args(model) if compiled_applies(model, len(p)) else None
    if args is None:
        return refine_numpy(model, p, model.inverse_raw(p) if d is None else d, steps)
    from tendonlab.control.learned import _kernels  # lazy: numba compiles it

    net, mem, inv = args
    if d is None and not inv[0]:
        d = model.inverse_raw(p)
    x0 = p if d is None else d
    limit = float(model.rails.max_displacement)
    x, r, err, _, amb, d = _kernels.descend(x0, p, net, mem, int(steps), CONVERGED_MM, limit, _DAMPING, _NO_FIRST,
                                            inv if d is None else _NO_INVERSE)
    k = model.config.starts - 1
    if (err.max() > RESTART_MM or amb.any()) and model._tip_tree is not None and k > 0:
        again = np.flatnonzero((err > RESTART_MM) & ~amb)
        if again.size:
            _, idx = model._tip_tree.query(p[again], k=k)
            idx = np.asarray(idx).reshape(-1)
            starts = model.memory[0][idx]
            first = _memory_at_training_rows(model)[idx]
            x2, r2, e2, _, amb2, _ = _kernels.descend(starts, np.repeat(p[again], k, axis=0), net, mem, int(steps), CONVERGED_MM, limit,
                                                      _DAMPING, first, _NO_INVERSE)
            amb[again] |= amb2.reshape(-1, k).any(axis=1)
            e2 = e2.reshape(-1, k)
            best = np.argmin(e2, axis=1)  # the first of equals, as solve
            e_best = e2[np.arange(len(again)), best]
            better = (e_best < err[again]) & ~amb[again]
            pick = (np.arange(len(again)) * k + best)[better]
            rows = again[better]
            x[rows], r[rows], err[rows] = x2[pick], r2[pick], e_best[better]
    if amb.any():
        rows = np.flatnonzero(amb)
        x[rows], r[rows] = refine_numpy(model, p[rows], d[rows], steps)
    return x, r


def refine_numpy(model: "SupervisedModel", p: np.ndarray, d: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`refine` with the one solver (:func:`tendonlab.kinematics.solver.solve`) on the whole
    batch: any number of cables and any forward network.

    Examples
    --------
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.control.learned.mlp import Normaliser
    >>> from tendonlab.control.learned.model import SupervisedModel
    >>> from tendonlab.rails import Rails
    >>> rng = np.random.default_rng(0)
    >>> model = SupervisedModel(inverse_layers=[(rng.normal(size=(3, 3)), np.zeros(3))],
    ...     forward_layers=[(rng.normal(size=(8, 3)), np.zeros(8)), (rng.normal(size=(3, 8)), np.zeros(3))],
    ...     config=TrainConfig(forward=NetConfig(depth=1, width=8)), tip_norm=Normaliser(np.zeros(3), np.ones(3)),
    ...     rails=Rails(), frame="base")
    >>> targets = model.forward(np.array([[0.0, 2.0, 5.0]]))
    >>> d, residual = refine_numpy(model, targets, model.inverse_raw(targets), 3)
    >>> bool(np.allclose(d, refine(model, targets, 3)[0], rtol=0, atol=1e-9))
    True
    """
    k = model.config.starts - 1
    restarts = None
    if model._tip_tree is not None and k > 0:

        def restarts(rows: np.ndarray) -> np.ndarray:
            _, idx = model._tip_tree.query(p[rows], k=k)
            return model.memory[0][np.asarray(idx).reshape(len(rows), k)]

    def residual(x: np.ndarray, rows: np.ndarray):
        tip, J = model._tip_and_jacobian(x, compiled=False)  # numpy throughout, the memory's k-d tree too
        return tip - p[rows], J

    result = solve(
        residual,
        d[:, None, :],
        with_jacobian=True,
        project=to_canonical,
        step=canonical_step_rule(model.rails, damping=_DAMPING),
        max_iterations=steps,
        tries=2,
        tolerance=CONVERGED_MM,
        restarts=restarts,
        restart_above=RESTART_MM,
    )
    return result.solution, result.residual


def _memory_at_training_rows(model: "SupervisedModel") -> np.ndarray:
    """The memory term ``(M, 3)`` mm at every training command (the restarts' starts, where
    neighbours often tie for the eighth place): the k-d tree's, computed once on first use."""
    if model._memory_at_rows is None:
        memory = model._memory
        model._memory_at_rows = memory._tree_term(memory.actions) if memory is not None else np.zeros((len(model.memory[0]), 3))
    return model._memory_at_rows


def _kernel_args(model: "SupervisedModel"):
    """The compiled refinement's forward network, memory and inverse network arguments (kept on
    the model); None where the memory's cells do not fit the compiled lookup."""
    if model._kernel is not None:
        return model._kernel or None
    (W1, b1), (W2, b2) = model._fwd.layers
    M = model.rails.max_displacement
    std, mean = model.tip_norm.std, model.tip_norm.mean
    net = (2.0 / M, np.ascontiguousarray(W1.T), np.ascontiguousarray(b1), np.ascontiguousarray(W2), np.ascontiguousarray(b2),
           np.ascontiguousarray(model._fwd._K), np.ascontiguousarray(model._jacobian_scale.reshape(3)),
           np.asarray(mean, dtype=float), np.asarray(std, dtype=float))
    memory = model._memory
    grid = memory._grid_cells() if memory is not None else None
    if memory is None:
        empty = np.zeros((1, 3))
        mem = (False, np.zeros(3), 1.0, np.ones(3, dtype=np.int64), np.zeros(2, dtype=np.int64), np.zeros(1, dtype=np.int64),
               empty, empty, 1.0, 0.0, NEIGHBOURS)
    elif grid:
        low, cell, counts, starts, order = grid
        mem = (True, low, cell, counts, starts, order, memory.actions, memory.residuals, memory.scale, memory.radius * memory.radius,
               NEIGHBOURS)
    else:
        mem = None
    layers = model._inv.layers
    if model._inv.activation == "tanh" and layers[0][0].shape[1] == 3:
        flat = np.concatenate([np.concatenate([np.ravel(W), np.ravel(b)]) for W, b in layers]).astype(float)
        shapes = np.array([W.shape for W, _ in layers], dtype=np.int64)
        inv = (True, flat, shapes, np.asarray(model.tip_norm.mean, dtype=float), np.asarray(model.tip_norm.std, dtype=float))
    else:
        inv = _NO_INVERSE
    model._kernel = () if mem is None else (net, mem, inv)
    return model._kernel or None
