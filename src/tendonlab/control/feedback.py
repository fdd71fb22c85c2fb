"""Closed-loop feedback (the thesis's proposed future work), on the canonical Gauss-Newton step of
:func:`tendonlab.kinematics.canonical.canonical_step`.

:class:`FeedbackController` wraps any controller: it sends the inner controller's command,
measures, and makes up to ``K`` corrective moves ``d <- d_best + step(J, target - tip_best)`` with the
Jacobian of a forward model (a learned one's, or the constant-curvature model's), updated after
every move by Broyden's rank-one rule from the measured change of the tip, stopping when
the measured error is below ``tol`` mm. Each correction starts from the best command measured so
far; if the last move was worse, one more move goes back to the best command (so a point may see
``K + 2`` commands in all: the first, ``K`` corrections, the return).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tendonlab.control.base import Controller, ControllerError, Reach
from tendonlab.kinematics.canonical import canonical_step
from tendonlab.robots.base import Robot


class FeedbackController(Controller):
    """Any controller plus up to ``iterations`` corrective moves from the measured tip.

    ``jacobian``: a callable ``(N, n)`` mm -> ``(N, 3, n)`` (a forward model's Jacobian, in the
    robot's frame). ``tol``: stop when the measured error is below this (mm). ``gain``: fraction of
    the Gauss-Newton step taken per move (1 = full step).
    """

    def __init__(self, inner: Controller, jacobian: Callable[[np.ndarray], np.ndarray], iterations: int = 3, *,
                 tol: float = 0.02, gain: float = 1.0, damping: float = 1e-3, broyden: bool = True) -> None:
        if int(iterations) != iterations or iterations < 0:
            raise ControllerError(f"feedback: iterations must be an integer >= 0, got {iterations}")
        self.inner = inner
        self.rails = inner.rails
        self._jacobian = jacobian
        self.iterations = int(iterations)
        self.tol = float(tol)
        self.gain = float(gain)
        self.damping = float(damping)
        self.broyden = bool(broyden)
        self.name = f"{inner.name}+feedback{self.iterations}"
        self.frame = inner.frame

    def predict(self, targets) -> np.ndarray:
        """The inner controller's open-loop commands ``(N, n)`` mm for targets ``(N, 3)`` mm."""
        return self.inner.predict(targets)

    def jacobian(self, d) -> np.ndarray:
        """``(N, 3, n)`` d(tip)/d(command) (mm/mm) at commands ``(N, n)`` mm: the Jacobian given."""
        return self._jacobian(d)

    def check_robot(self, robot: Robot) -> None:
        """The inner controller's check (rails, frame)."""
        self.inner.check_robot(robot)

    def frame_fix(self, frame: str | None) -> str:
        """The inner controller's hint for another frame."""
        return self.inner.frame_fix(frame)

    def reach(self, robot: Robot, target) -> Reach:
        """The inner command, then up to ``iterations`` corrections towards ``target`` ``(3,)`` mm
        (module docstring): every command sent ``(k, n)`` mm and the final measured tip."""
        target = np.asarray(target, dtype=float)
        d = robot.move(self.inner.predict(target))
        commands = [d]
        tip = robot.measure()
        best_e, best_d, best_tip = np.linalg.norm(tip - target), d, tip
        J = np.asarray(self._jacobian(d[None, :]))[0]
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
                    J = np.asarray(self._jacobian(d[None, :]))[0]
        if not np.array_equal(best_d, d):
            d = robot.move(best_d)  # the last move made it worse: back to the best command
            commands.append(d)
            tip = robot.measure()
        return Reach(commands=np.array(commands), tip=tip)


def jacobian_of(controller: Controller) -> Callable[[np.ndarray], np.ndarray]:
    """The forward-model Jacobian a controller offers for feedback (``controller.jacobian``:
    ``(N, n)`` mm -> ``(N, 3, n)`` mm/mm); refused up front for a controller without one."""
    if not controller.has_forward_model:
        raise ControllerError(
            f"feedback: {controller.name} has no forward model to take a Jacobian from; use a model:PATH or cc controller"
        )
    return controller.jacobian
