"""The Controller interface: targets in, displacement commands out, optionally closed loop.

``predict(targets)`` is the open-loop map ``(N, 3)`` mm -> ``(N, n)`` mm of commands on the rails.
``reach(robot, target)`` drives a robot towards one target and reports every command sent, the
final measured tip and the steps taken; the default sends ``predict(target)`` once (the thesis's
Algorithm 9), closed-loop controllers (feedback refinement, RL agents) override it.
``reach_many(model, targets)`` is the same episode for many targets at once on a noise-free
kinematic model (a batch, for speed); :func:`tendonlab.control.follow.follow` uses it when it is
given a model instead of a robot.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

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
    rails: Rails
    name: str = "controller"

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

    def reach(self, robot: Robot, target) -> Reach:
        """Send ``predict(target)`` once (``target`` ``(3,)`` mm) and measure the tip."""
        command = robot.move(self.predict(np.asarray(target, dtype=float)))
        return Reach(commands=command[None, :], tip=robot.measure())

    def reach_many(self, model, targets) -> BatchReach:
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
