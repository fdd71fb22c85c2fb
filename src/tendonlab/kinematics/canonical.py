"""The canonical Gauss-Newton step: the one correction rule used everywhere a command is improved
from a tip error (the measured tip in feedback, a model's predicted tip in learned-model
refinement, the residual model's inverse and the reachable surface).

It works in the *canonical* coordinates (the smallest cable stays at zero): the free cables move by
damped least squares on the Jacobian columns of those cables, the result is made canonical again
(subtract its minimum: crossing onto a neighbouring face of the actuation cube) and the step is
shortened, never the command clipped, so that no cable leaves its rail.
"""

from __future__ import annotations

import numpy as np

from tendonlab.kinematics.solver import backtrack
from tendonlab.rails import Rails

__all__ = ["canonical_step", "canonical_step_rule", "to_canonical"]

#: Halvings of a step that would leave the rail before it is refused.
_RAIL_TRIES = 30


def to_canonical(d: np.ndarray) -> np.ndarray:
    """``(N, n)`` mm commands with the same bend and the smallest cable at zero.

    Examples
    --------
    >>> to_canonical(np.array([[3.0, 6.0, 1.0]]))
    array([[2., 5., 0.]])
    """
    return d - d.min(axis=1, keepdims=True)


def canonical_step(d: np.ndarray, J: np.ndarray, error: np.ndarray, rails: Rails, *, damping: float = 1e-3, gain: float = 1.0) -> np.ndarray:
    """One damped Gauss-Newton correction of canonical commands, kept on the rails.

    ``d``: ``(N, n)`` mm canonical commands; ``J``: ``(N, 3, n)`` d(tip)/d(d) at ``d``;
    ``error``: ``(N, 3)`` mm, target minus tip. Returns new canonical ``(N, n)`` mm commands.
    ``damping`` (relative to the mean squared column norm) regularises nearly singular Jacobians
    (the straight pose). Vectorised over the batch.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model = ConstantCurvature()
    >>> d = np.array([[0.0, 2.0, 0.0]])
    >>> target = model.forward([[0.0, 3.0, 0.0]])
    >>> new = canonical_step(d, model.jacobian(d), target - model.forward(d), model.rails)
    >>> new.round(2)
    array([[0., 3., 0.]])
    """
    d = np.atleast_2d(np.asarray(d, dtype=float))
    J = np.asarray(J, dtype=float).reshape(len(d), 3, d.shape[1])
    error = np.atleast_2d(error)
    N, n = d.shape
    low = np.argmin(d, axis=1)
    if n == 3:
        step = _direction_two_free(J, error, low, damping) * gain
    else:
        # The lowest cable stays at zero: zero its Jacobian column; with the damping on the
        # diagonal its row of the normal equations then reads lam * delta_low = 0.
        keep = np.ones((N, n))
        keep[np.arange(N), low] = 0.0
        A = J * keep[:, None, :]
        AtA = np.matmul(A.transpose(0, 2, 1), A)
        lam = damping * np.trace(AtA, axis1=1, axis2=2) / (n - 1) + 1e-12
        AtA = AtA + lam[:, None, None] * np.eye(n)
        step = np.linalg.solve(AtA, np.matmul(A.transpose(0, 2, 1), error[:, :, None]))[..., 0] * gain * keep
    # Shorten the step (a line search on the rail bound), never clip the result. Rows that never
    # fit (already on a rail edge, step outwards) keep their command.
    limit = rails.max_displacement
    full = to_canonical(d + step)
    if full.max() <= limit:  # the full step stays on the rails (backtrack's first trial, done here)
        return full
    out, _ = backtrack(d, step, lambda trial, idx: trial.max(axis=1) <= limit, project=to_canonical, tries=_RAIL_TRIES)
    return out


#: For three cables, the two that move when cable ``k`` (the lowest) stays at zero.
_FREE_OF_THREE = np.array([[1, 2], [0, 2], [0, 1]])


def _direction_two_free(J: np.ndarray, error: np.ndarray, low: np.ndarray, damping: float) -> np.ndarray:
    """The damped step of :func:`canonical_step` for three cables ``(N, 3)``: the lowest stays,
    the normal equations of the other two (2 x 2, damped by ``damping`` times their mean squared
    column norm) in closed form, the same for one row as for a batch."""
    free = _FREE_OF_THREE[low]  # (N, 2)
    rows = np.arange(len(J))
    A = J[rows[:, None], :, free]  # (N, 2, 3): the free cables' Jacobian columns, as rows
    P = A @ A.transpose(0, 2, 1)  # (N, 2, 2) normal matrix
    g = (A @ error[:, :, None])[:, :, 0]  # (N, 2)
    a, b, c = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
    lam = damping * (a + c) / 2.0 + 1e-12
    a, c = a + lam, c + lam
    det = a * c - b * b
    step = np.zeros((len(J), 3))
    step[rows, free[:, 0]] = (c * g[:, 0] - b * g[:, 1]) / det
    step[rows, free[:, 1]] = (a * g[:, 1] - b * g[:, 0]) / det
    return step


def canonical_step_rule(rails: Rails, *, damping: float = 1e-3, gain: float = 1.0):
    """:func:`canonical_step` as the ``step`` of :func:`tendonlab.kinematics.solver.solve`.

    Unknowns: canonical commands ``(M, n)`` mm; residual: tip minus target ``(M, 3)`` mm. Use with
    ``project=to_canonical``.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.solver import solve
    >>> model = ConstantCurvature()
    >>> target = model.forward([[0.0, 3.0, 1.0]])
    >>> result = solve(lambda d, rows: model.forward(d) - target[rows], np.array([[[0.0, 1.0, 1.0]]]),
    ...                jacobian=lambda d, rows: model.jacobian(d), project=to_canonical,
    ...                step=canonical_step_rule(model.rails), tolerance=1e-9)
    >>> result.solution.round(3), bool(result.converged[0])
    (array([[0., 3., 1.]]), True)
    """

    def step(d, r, J, rows):
        return canonical_step(d, J, -r, rails, damping=damping, gain=gain)

    return step
