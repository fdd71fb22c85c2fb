"""Closed-loop feedback (the thesis's proposed future work) that accounts for measurement noise, on
the canonical Gauss-Newton step of :func:`tendonlab.kinematics.canonical.canonical_step`.

:class:`FeedbackController` wraps any controller: it sends the inner controller's command,
measures, and makes up to ``K`` corrective moves ``d <- d + step(J, w * (target - tip))`` with the
Jacobian of a forward model (a learned one's, or the constant-curvature model's), updated after
every move by Broyden's rank-one rule from the measured change of the tip.

A measured tip carries the tracker's noise: ``sigma`` mm per axis in one frame, ``sigma / sqrt(F)``
in the mean of ``F`` frames (``frames``), so the measured error ``e`` of a perfect command still has
an RMS length ``r = sqrt(3) * sigma / sqrt(F)``. The correction accounts for it (``noise``: sigma,
by default the robot's :attr:`~tendonlab.robots.Robot.noise_std`):

* **noise band**: no move while ``|e| <= band * r`` (the error cannot be told from noise);
* **trust weight**: the step corrects ``w * e`` with ``w = 1 - r**2 / |e|**2`` (the shrinkage that
  minimises the expected squared error after the move): a large error is corrected in full, one
  near the noise only in part, so with the default ``band = 1`` the step grows from zero at the
  band's edge. ``band = 2`` moves a perfect command in fewer than 1 % of its measurements: safer
  for single, unaveraged frames of a noisy tracker, but it leaves more of the small errors;
* **robust Jacobian update**: the Broyden correction is weighted by how far the predicted change
  of the tip stands above the noise of the measured change (``|J s|**2 / (|J s|**2 + 2 r**2)``), so
  a small move lost in noise does not overwrite the model's Jacobian with noise;
* **no improvement, stop**: a correction is kept only if the measured error fell; the next one
  starts from the last command kept (with the Jacobian updated by the failed move), and after
  ``patience`` failures in a row (default 2) the episode ends; the robot goes back to the last
  command kept if it is not there.

Without noise (``sigma = 0``: the deterministic data twin, the noise-free ``cc`` robot) the band
is zero and the weights one: plain Broyden-updated Gauss-Newton, stopping below ``tol`` mm. A point sees at most ``K + 2`` commands: the first, ``K`` corrections, the return.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tendonlab.control.base import Controller, ControllerError, Reach
from tendonlab.kinematics.canonical import canonical_step
from tendonlab.robots.base import Robot


class FeedbackController(Controller):
    """Any controller plus up to ``iterations`` noise-aware corrective moves from the measured tip.

    ``jacobian``: a callable ``(N, n)`` mm -> ``(N, 3, n)`` (a forward model's Jacobian, in the
    robot's frame). ``tol``: stop when the measured error is below this (mm). ``gain``: fraction of
    the Gauss-Newton step taken per move (1 = full step). ``noise``: the tracker's per-axis noise
    in one frame (mm); None takes the robot's ``noise_std`` (0 when the robot does not know it).
    ``band``: the noise band in RMS noise lengths; ``patience``: the failed corrections in a row
    that end an episode (module docstring). Example::

        fb = FeedbackController(ctrl, ctrl.jacobian, 3)
        reach = fb.reach(make_robot("sim:structure1", seed=0), [10.0, 0.0, 105.0], frames=16)
    """

    def __init__(self, inner: Controller, jacobian: Callable[[np.ndarray], np.ndarray], iterations: int = 3, *,
                 tol: float = 0.02, gain: float = 1.0, damping: float = 1e-3, broyden: bool = True,
                 noise: float | None = None, band: float = 1.0, patience: int = 2) -> None:
        if int(iterations) != iterations or iterations < 0:
            raise ControllerError(f"feedback: iterations must be an integer >= 0, got {iterations}")
        if noise is not None and not (np.isfinite(noise) and noise >= 0):
            raise ControllerError(f"feedback: noise must be a finite number of mm >= 0 (or None: the robot's), got {noise}")
        if not (np.isfinite(band) and band >= 0):
            raise ControllerError(f"feedback: band must be a finite number >= 0 (RMS noise lengths), got {band}")
        if int(patience) != patience or patience < 1:
            raise ControllerError(f"feedback: patience must be an integer >= 1, got {patience}")
        self.inner = inner
        self.rails = inner.rails
        self._jacobian = jacobian
        self.iterations = int(iterations)
        self.tol = float(tol)
        self.gain = float(gain)
        self.damping = float(damping)
        self.broyden = bool(broyden)
        self.noise = None if noise is None else float(noise)
        self.band = float(band)
        self.patience = int(patience)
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

    def workspace(self, robot=None):
        """The inner controller's knowledge of the workspace."""
        return self.inner.workspace(robot)

    def frame_fix(self, frame: str | None) -> str:
        """The inner controller's hint for another frame."""
        return self.inner.frame_fix(frame)

    def measurement_noise(self, robot: Robot, frames: int | None = None) -> float:
        """Per-axis noise (mm) of one measurement of ``frames`` frames on ``robot``: ``noise`` (or
        the robot's ``noise_std``, 0 when unknown) over ``sqrt(frames)``."""
        sigma = self.noise if self.noise is not None else (robot.noise_std or 0.0)
        return float(sigma) / np.sqrt(robot.default_frames if frames is None else frames)

    def reach(self, robot: Robot, target, *, frames: int | None = None) -> Reach:
        """The inner command, then up to ``iterations`` corrections towards ``target`` ``(3,)`` mm
        (module docstring), every measurement the mean of ``frames`` frames (None: the robot's
        default): every command sent ``(k, n)`` mm and the final measured tip."""
        target = np.asarray(target, dtype=float)
        sigma = self.measurement_noise(robot, frames)
        rms2 = 3.0 * sigma**2  # expected squared length of one measurement's noise
        d = robot.move(self.inner.predict(target))
        commands = [d]
        tip = robot.measure(frames=frames)
        J = np.asarray(self._jacobian(d[None, :]))[0]
        failures = 0
        for _ in range(self.iterations):
            err = target - tip
            e2 = float(err @ err)
            if e2 < self.tol**2 or e2 <= self.band**2 * rms2:
                break  # close enough, or within the noise band: a move would chase noise
            weight = 1.0 - rms2 / e2  # trust in the measured error
            new = canonical_step(d[None, :], J[None], weight * err[None, :], self.rails, damping=self.damping, gain=self.gain)[0]
            if np.allclose(new, d, atol=1e-9):
                break
            moved = robot.move(new)
            commands.append(moved)
            new_tip = robot.measure(frames=frames)
            if self.broyden:
                # Broyden's rank-one update: make J agree with the move just measured, so that a
                # model wrong about this robot (another structure, a step in the data) still
                # converges; weighted by how far the predicted change stands above the noise.
                step = moved - d
                predicted = J @ step
                p2 = float(predicted @ predicted)
                trust = 1.0 if rms2 == 0.0 else p2 / (p2 + 2.0 * rms2)
                J = J + trust * np.outer((new_tip - tip) - predicted, step) / (step @ step)
            if np.linalg.norm(target - new_tip) < np.sqrt(e2):
                d, tip, failures = moved, new_tip, 0
                if not self.broyden:
                    J = np.asarray(self._jacobian(d[None, :]))[0]
                continue
            failures += 1
            if failures >= self.patience:
                break
        if not np.array_equal(commands[-1], d):
            d = robot.move(d)  # the last correction did not improve: back to the command it left
            commands.append(d)
            tip = robot.measure(frames=frames)
        return Reach(commands=np.array(commands), tip=tip)


def jacobian_of(controller: Controller) -> Callable[[np.ndarray], np.ndarray]:
    """The forward-model Jacobian a controller offers for feedback (``controller.jacobian``:
    ``(N, n)`` mm -> ``(N, 3, n)`` mm/mm); refused up front for a controller without one.

    Examples
    --------
    >>> from tendonlab import make_controller
    >>> jacobian = jacobian_of(make_controller("cc"))
    >>> jacobian(np.zeros((2, 3))).shape
    (2, 3, 3)
    """
    if not controller.has_forward_model:
        raise ControllerError(
            f"feedback: {controller.name} has no forward model to take a Jacobian from; use a model:PATH or cc controller"
        )
    return controller.jacobian
