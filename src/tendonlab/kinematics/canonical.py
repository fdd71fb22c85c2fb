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
    """``(N, n)`` mm commands with the same bend and the smallest cable at zero."""
    return d - d.min(axis=1, keepdims=True)


def canonical_step(d: np.ndarray, J: np.ndarray, error: np.ndarray, rails: Rails, *, damping: float = 1e-3, gain: float = 1.0) -> np.ndarray:
    """One damped Gauss-Newton correction of canonical commands, kept on the rails.

    ``d``: ``(N, n)`` mm canonical commands; ``J``: ``(N, 3, n)`` d(tip)/d(d) at ``d``;
    ``error``: ``(N, 3)`` mm, target minus tip. Returns new canonical ``(N, n)`` mm commands.
    ``damping`` (relative to the mean squared column norm) regularises nearly singular Jacobians
    (the straight pose). Vectorised over the batch.
    """
    d = np.atleast_2d(np.asarray(d, dtype=float))
    J = np.asarray(J, dtype=float).reshape(len(d), 3, d.shape[1])
    error = np.atleast_2d(error)
    N, n = d.shape
    if N == 1:
        step = _canonical_direction_one(d[0], J[0], error[0], damping, gain)[None, :]
    else:
        # The lowest cable stays at zero: zero its Jacobian column; with the damping on the
        # diagonal its row of the normal equations then reads lam * delta_low = 0.
        keep = np.ones((N, n))
        keep[np.arange(N), np.argmin(d, axis=1)] = 0.0
        A = J * keep[:, None, :]
        AtA = np.matmul(A.transpose(0, 2, 1), A)
        lam = damping * np.trace(AtA, axis1=1, axis2=2) / (n - 1) + 1e-12
        AtA = AtA + lam[:, None, None] * np.eye(n)
        step = np.linalg.solve(AtA, np.matmul(A.transpose(0, 2, 1), error[:, :, None]))[..., 0] * gain * keep
    # Shorten the step (a line search on the rail bound), never clip the result. Rows that never
    # fit (already on a rail edge, step outwards) keep their command.
    limit = rails.max_displacement
    out, _ = backtrack(d, step, lambda trial, idx: trial.max(axis=1) <= limit, project=to_canonical, tries=_RAIL_TRIES)
    return out


def _canonical_direction_one(d, J, error, damping, gain):
    """The step of :func:`canonical_step` for one command ``(n,)``, without batched linear algebra."""
    low = int(np.argmin(d))
    A = J.copy()
    A[:, low] = 0.0
    AtA = A.T @ A
    n = len(d)
    AtA[np.diag_indices(n)] += damping * np.trace(AtA) / (n - 1) + 1e-12
    step = np.linalg.solve(AtA, A.T @ error) * gain
    step[low] = 0.0
    return step


def canonical_step_rule(rails: Rails, *, damping: float = 1e-3, gain: float = 1.0):
    """:func:`canonical_step` as the ``step`` of :func:`tendonlab.kinematics.solver.solve`.

    Unknowns: canonical commands ``(M, n)`` mm; residual: tip minus target ``(M, 3)`` mm. Use with
    ``project=to_canonical``.
    """

    def step(d, r, J, rows):
        return canonical_step(d, J, -r, rails, damping=damping, gain=gain)

    return step
