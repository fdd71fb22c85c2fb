"""The Controller interface: targets in, displacement commands out, optionally closed loop.

``predict(targets)`` is the open-loop map ``(N, 3)`` mm -> ``(N, n)`` mm of commands on the rails.
``reach(robot, target, frames=F)`` drives a robot towards one target, every measurement the mean
of ``F`` tracker frames, and reports every command sent, the final measured tip and the steps taken; the default sends ``predict(target)`` once (the thesis's
Algorithm 9), closed-loop controllers (feedback refinement, RL agents) override it.
``reach_many(model, targets)`` is the same episode for many targets at once on a noise-free
kinematic model (a batch, for speed); :func:`tendonlab.control.follow.follow` uses it when it is
given a model instead of a robot.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from tendonlab.kinematics.base import ForwardMap
from tendonlab.rails import Rails
from tendonlab.robots.base import Robot


class ControllerError(ValueError):
    """A controller that cannot serve a request (wrong robot, unreachable target, bad file)."""


@dataclass
class Reach:
    """One target's episode: every command sent ``(k, n)`` mm, the final measured tip ``(3,)`` mm
    and the steps taken (``steps``; defaults to ``k``; an agent counts refused steps too)."""

    commands: np.ndarray
    tip: np.ndarray
    steps: int | None = None

    def __post_init__(self) -> None:
        self.steps = int(len(self.commands) if self.steps is None else self.steps)


@dataclass
class BatchReach:
    """Episodes for ``N`` targets on a noise-free model: final commands ``(N, n)`` mm, final tips
    ``(N, 3)`` mm and the steps taken ``(N,)``."""

    commands: np.ndarray
    tips: np.ndarray
    steps: np.ndarray

    def errors(self, targets) -> np.ndarray:
        """``(N,)`` mm: distance of each final tip to its target ``(N, 3)`` mm."""
        return np.linalg.norm(self.tips - np.asarray(targets, dtype=float), axis=1)


class Controller(ABC):
    """Base class of every controller: targets ``(N, 3)`` mm in, commands ``(N, n)`` mm out.

    Subclasses set ``rails`` (the cables and travel they command) and ``name``, and implement
    :meth:`predict`. ``frame`` names the frame of the targets: ``"base"`` for a controller made
    on a model, ``"tracker"`` for one made on measured data. A controller with a forward model
    overrides :meth:`jacobian` (feedback refinement needs it).

    Example::

        from tendonlab import make_controller, make_robot
        robot = make_robot("sim:structure1", seed=0)
        controller = make_controller("cc", robot=robot)
        commands = controller.predict([[5.0, 0.0, 105.0]])   # (1, 3) mm
    """

    rails: Rails
    name: str = "controller"
    frame: str = "base"

    @abstractmethod
    def predict(self, targets) -> np.ndarray:
        """Commands ``(N, n)`` mm for targets ``(N, 3)`` mm (a ``(3,)`` target gives ``(n,)``)."""

    def check_robot(self, robot: Robot) -> None:
        """Refuse a robot with other cables or rails than this controller was made for."""
        if robot.rails != self.rails:
            raise ControllerError(
                f"{self.name} was made for {self.rails.n_cables} cables on 0..{self.rails.max_displacement:g} mm "
                f"rails; {robot.name} has {robot.rails.n_cables} cables on 0..{robot.rails.max_displacement:g} mm"
            )

    @property
    def has_forward_model(self) -> bool:
        """Whether this controller overrides :meth:`jacobian` (has a forward model to differentiate)."""
        return type(self).jacobian is not Controller.jacobian

    def jacobian(self, d) -> np.ndarray:
        """``(N, 3, n)`` d(tip)/d(command) (mm/mm) of the controller's forward model at commands
        ``(N, n)`` mm, in :attr:`frame`. This default raises :class:`ControllerError`: the
        controller has no forward model."""
        raise ControllerError(f"{self.name} has no forward model to take a Jacobian from; use a model:PATH or cc controller")

    def reach(self, robot: Robot, target, *, frames: int | None = None) -> Reach:
        """Send ``predict(target)`` once (``target`` ``(3,)`` mm) and measure the tip (the mean of
        ``frames`` frames; None: the robot's default)."""
        command = robot.move(self.predict(np.asarray(target, dtype=float)))
        return Reach(commands=command[None, :], tip=robot.measure(frames=frames))

    def reach_many(self, model: ForwardMap, targets) -> BatchReach:
        """:meth:`reach` from home for each target ``(N, 3)`` mm on a noise-free ``model`` (with
        ``forward`` ``(N, n)`` mm -> ``(N, 3)`` mm), as one batch; each row is one step.

        Only the open-loop :meth:`reach` has this default; a controller that overrides
        :meth:`reach` must override this too, or it refuses.
        """
        if type(self).reach is not Controller.reach:
            raise ControllerError(
                f"{self.name} has no batched episode on a model; follow it on a robot instead (e.g. make_robot('cc'))"
            )
        commands = self.rails.check(self.predict(np.atleast_2d(targets)), what=f"{self.name} on the model")
        tips = np.asarray(model.forward(commands), dtype=float).reshape(len(commands), 3)
        return BatchReach(commands, tips, np.ones(len(commands), dtype=np.int64))
