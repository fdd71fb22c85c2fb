"""Closed-loop feedback (the thesis's proposed future work) and the canonical Gauss-Newton step.

:func:`canonical_step` is the one correction rule used everywhere a command is improved from a
tip error: the measured tip in :class:`FeedbackController`, a model's predicted tip in the
supervised model's refinement and the residual model's inverse. It works in the *canonical*
coordinates (the smallest cable stays at zero): the free cables move by damped least squares on
the Jacobian columns of those cables, the result is made canonical again (subtract its minimum:
crossing onto a neighbouring face of the actuation cube) and the step is shortened, never the
command clipped, so that no cable leaves its rail.

:class:`FeedbackController` wraps any controller: it sends the inner controller's command,
measures, and makes up to ``K`` corrective moves ``d <- d_best + step(J, target - tip_best)`` with the
Jacobian of a forward model (a learned one's, or the constant-curvature model's), updated after
every move by Broyden's rank-one rule from the measured change of the tip, stopping when
the measured error is below ``tol`` mm. Each correction starts from the best command measured so
far; if the last move was worse, one more move goes back to the best command (so a point may see
``K + 2`` commands in all: the first, ``K`` corrections, the return).
"""

from __future__ import annotations

import numpy as np

from tendonlab.control.base import Controller, ControllerError, Reach
from tendonlab.rails import Rails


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
        return _canonical_step_one(d[0], J[0], error[0], rails, damping, gain)[None, :]
    # The lowest cable stays at zero: zero its Jacobian column; with the damping on the diagonal
    # its row of the normal equations then reads lam * delta_low = 0.
    keep = np.ones((N, n))
    keep[np.arange(N), np.argmin(d, axis=1)] = 0.0
    A = J * keep[:, None, :]
    AtA = np.matmul(A.transpose(0, 2, 1), A)
    lam = damping * np.trace(AtA, axis1=1, axis2=2) / (n - 1) + 1e-12
    AtA = AtA + lam[:, None, None] * np.eye(n)
    step = np.linalg.solve(AtA, np.matmul(A.transpose(0, 2, 1), error[:, :, None]))[..., 0] * gain * keep
    # Shorten the step (a line search on the rail bound), never clip the result.
    alpha = np.ones(N)
    out = d.copy()
    todo = np.ones(N, dtype=bool)
    for _ in range(30):
        new = d[todo] + alpha[todo, None] * step[todo]
        new = new - new.min(axis=1, keepdims=True)
        ok = new.max(axis=1) <= rails.max_displacement
        rows = np.flatnonzero(todo)
        out[rows[ok]] = new[ok]
        todo[rows[ok]] = False
        if not todo.any():
            break
        alpha[todo] *= 0.5
    return out  # rows that never fit (already on a rail edge, step outwards) keep their command


def _canonical_step_one(d, J, error, rails, damping, gain):
    """:func:`canonical_step` for one command, without batched linear algebra (latency)."""
    low = int(np.argmin(d))
    A = J.copy()
    A[:, low] = 0.0
    AtA = A.T @ A
    n = len(d)
    AtA[np.diag_indices(n)] += damping * np.trace(AtA) / (n - 1) + 1e-12
    step = np.linalg.solve(AtA, A.T @ error) * gain
    step[low] = 0.0
    alpha = 1.0
    for _ in range(30):
        new = d + alpha * step
        new = new - new.min()
        if new.max() <= rails.max_displacement:
            return new
        alpha *= 0.5
    return d.copy()


class FeedbackController(Controller):
    """Any controller plus up to ``iterations`` corrective moves from the measured tip.

    ``jacobian``: a callable ``(N, n)`` mm -> ``(N, 3, n)`` (a forward model's Jacobian, in the
    robot's frame). ``tol``: stop when the measured error is below this (mm). ``gain``: fraction of
    the Gauss-Newton step taken per move (1 = full step).
    """

    def __init__(self, inner: Controller, jacobian, iterations: int = 3, *, tol: float = 0.02, gain: float = 1.0, damping: float = 1e-3,
                 broyden: bool = True) -> None:
        if int(iterations) != iterations or iterations < 0:
            raise ControllerError(f"feedback: iterations must be an integer >= 0, got {iterations}")
        self.inner = inner
        self.rails = inner.rails
        self.jacobian = jacobian
        self.iterations = int(iterations)
        self.tol = float(tol)
        self.gain = float(gain)
        self.damping = float(damping)
        self.broyden = bool(broyden)
        self.name = f"{inner.name}+feedback{self.iterations}"
        self.frame = getattr(inner, "frame", None)

    def predict(self, targets) -> np.ndarray:
        return self.inner.predict(targets)

    def check_robot(self, robot) -> None:
        self.inner.check_robot(robot)

    def reach(self, robot, target) -> Reach:
        target = np.asarray(target, dtype=float)
        d = robot.move(self.inner.predict(target))
        commands = [d]
        tip = robot.measure()
        best_e, best_d, best_tip = np.linalg.norm(tip - target), d, tip
        J = np.asarray(self.jacobian(d[None, :]))[0]
        for _ in range(self.iterations):
            err = target - best_tip
            if np.linalg.norm(err) < self.tol:
                break
            # Every correction starts from the best command measured so far.
            new = canonical_step(best_d[None, :], J[None], err[None, :], self.rails, damping=self.damping, gain=self.gain)[0]
            if np.allclose(new, best_d, atol=1e-9):
                break
            d = robot.move(new)
            commands.append(d)
            tip = robot.measure()
            if self.broyden:
                # Broyden's rank-one update: make J agree with the move just measured, so that a
                # model wrong about this robot (another structure, a step in the data) still converges.
                step = d - best_d
                J = J + np.outer((tip - best_tip) - J @ step, step) / (step @ step)
            e = np.linalg.norm(tip - target)
            if e < best_e:
                best_e, best_d, best_tip = e, d, tip
                if not self.broyden:
                    J = np.asarray(self.jacobian(d[None, :]))[0]
        if not np.array_equal(best_d, d):
            d = robot.move(best_d)  # the last move made it worse: back to the best command
            commands.append(d)
            tip = robot.measure()
        return Reach(commands=np.array(commands), tip=tip)


def jacobian_of(controller) -> object:
    """The forward-model Jacobian a controller offers for feedback (``controller.jacobian``)."""
    jac = getattr(controller, "jacobian", None)
    if jac is None:
        raise ControllerError(
            f"feedback: {getattr(controller, 'name', controller)} has no forward model to take a Jacobian from; "
            "use a model:PATH or cc controller"
        )
    return jac
