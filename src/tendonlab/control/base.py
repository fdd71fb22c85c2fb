"""The Controller interface: targets in, displacement commands out, optionally closed loop.

``predict(targets)`` is the open-loop map ``(N, 3)`` mm -> ``(N, n)`` mm of commands on the rails.
``reach(robot, target)`` drives a robot towards one target and reports every command sent and the
final measured tip; the default sends ``predict(target)`` once (the thesis's Algorithm 9), closed-
loop controllers (feedback refinement, RL agents) override it.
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
    """One target's episode: every command sent ``(k, n)`` mm and the final measured tip ``(3,)``."""

    commands: np.ndarray
    tip: np.ndarray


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
        command = robot.move(self.predict(np.asarray(target, dtype=float)))
        return Reach(commands=command[None, :], tip=robot.measure())
