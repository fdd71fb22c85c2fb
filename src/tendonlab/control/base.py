"""The Controller interface: targets in, displacement commands out, optionally closed loop.

``predict(targets)`` is the open-loop map ``(N, 3)`` mm -> ``(N, n)`` mm of commands on the rails.
``reach(robot, target, frames=F)`` drives a robot towards one target, every measurement the mean
of ``F`` tracker frames, and reports every command sent, the final measured tip and the steps taken; the default sends ``predict(target)`` once (the thesis's
Algorithm 9), closed-loop controllers (feedback refinement, RL agents) override it.
``reach_many(model, targets)`` is the same episode for many targets at once on a noise-free
kinematic model (a batch, for speed); :func:`tendonlab.control.follow.follow` uses it when it is
given a model instead of a robot.

Frames (:mod:`tendonlab.frames`): ``frame`` is the frame a controller's targets and forward model
are in. :meth:`Controller.check_robot` and :meth:`Controller.check_model` refuse a robot or model
in another frame, the safety gate (:class:`~tendonlab.control.gate.SafetyGate`) targets declared
in another frame than they are reached in; each error names both frames and how to fix it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from tendonlab.frames import check_frames, frame_of
from tendonlab.kinematics.base import ForwardMap
from tendonlab.rails import Rails
from tendonlab.robots.base import Robot


class ControllerError(ValueError):
    """A controller that cannot serve a request (wrong robot, unreachable target, bad file).

    Examples
    --------
    >>> from tendonlab import make_controller, make_robot
    >>> make_controller("cc").check_robot(make_robot("sim:two-segment", seed=0))
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: cc was made for 3 cables on 0..10 mm rails; sim:two-segment has 6 cables on 0..10 mm
    """


@dataclass
class Reach:
    """One target's episode: every command sent ``(k, n)`` mm, the final measured tip ``(3,)`` mm
    and the steps taken (``steps``; defaults to ``k``; an agent counts refused steps too).

    Examples
    --------
    >>> from tendonlab import make_controller, make_robot
    >>> controller = make_controller("cc")
    >>> target = controller.forward(np.array([[2.0, 0.0, 0.0]]))[0]   # (3,) mm
    >>> reach = controller.reach(make_robot("cc"), target)
    >>> reach.commands.shape, reach.steps, round(float(np.linalg.norm(reach.tip - target)), 6)
    ((1, 3), 1, 0.0)
    """

    commands: np.ndarray
    tip: np.ndarray
    steps: int | None = None

    def __post_init__(self) -> None:
        self.steps = int(len(self.commands) if self.steps is None else self.steps)


@dataclass
class BatchReach:
    """Episodes for ``N`` targets on a noise-free model: final commands ``(N, n)`` mm, final tips
    ``(N, 3)`` mm and the steps taken ``(N,)``.

    Examples
    --------
    >>> from tendonlab import make_controller
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model = ConstantCurvature()
    >>> targets = model.forward(np.array([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]]))   # (2, 3) mm
    >>> batch = make_controller("cc").reach_many(model, targets)
    >>> batch.commands.shape, batch.tips.shape, batch.steps
    ((2, 3), (2, 3), array([1, 1]))
    >>> np.round(batch.errors(targets), 6)                                     # (N,) mm
    array([0., 0.])
    """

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
        """Refuse a robot with other cables or rails than this controller was made for, or one
        that measures in another frame than :attr:`frame` (:class:`~tendonlab.errors.FrameError`)."""
        self.check_rails(robot.rails, robot.name)
        self.check_frame(robot.frame, what=f"robot {robot.name} measures")

    def check_model(self, model: ForwardMap) -> None:
        """Refuse a noise-free model (``rails``, ``forward``; ``frame``, base when it has none) with
        other rails than this controller's, or in another frame than :attr:`frame`."""
        self.check_rails(model.rails, "the model")
        self.check_frame(frame_of(model, "base"), what=f"the model ({type(model).__name__}) is")

    def check_rails(self, rails: Rails, what: str) -> None:
        """Refuse ``rails`` (of the robot or model named ``what``) other than :attr:`rails`."""
        if rails != self.rails:
            raise ControllerError(
                f"{self.name} was made for {self.rails.n_cables} cables on 0..{self.rails.max_displacement:g} mm "
                f"rails; {what} has {rails.n_cables} cables on 0..{rails.max_displacement:g} mm"
            )

    def check_frame(self, frame: str | None, *, what: str = "the targets are") -> None:
        """Refuse something in ``frame`` (``what``: it and its verb) when this controller works in
        another; None (not known) is not checked. Example: ``make_controller("cc").check_frame("tracker")``
        raises ``the targets are in frame 'tracker' but controller cc works in frame 'base'; ...``."""
        check_frames(frame, self.frame, what=what, against=f"controller {self.name} works", fix=self.frame_fix(frame))

    def frame_fix(self, frame: str | None) -> str:
        """What to do when this controller meets something in ``frame``: a hint for the error."""
        return f"use a controller made for the {frame!r} frame"

    def workspace(self, robot: Robot | None = None):
        """What this controller knows of the reachable workspace, to judge targets against
        (:class:`~tendonlab.control.gate.SafetyGate`): an object with ``project(points)``
        ``(N, 3)`` -> ``(N, 3)`` mm giving each target's nearest reachable point in the frame it is
        reached in on ``robot`` (None: open loop, in :attr:`frame`). This default knows nothing
        (None): the gate asks the robot."""
        return None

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
