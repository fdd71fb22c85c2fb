"""The one safety gate between a controller and a robot: what may leave for the robot.

Every target a controller is asked to reach on a robot, and every command sent for it, passes
:class:`SafetyGate` once, where it is sent (:func:`~tendonlab.control.follow.follow`,
``tendonlab predict``, the console, the RL environment): targets must be finite ``(N, 3)`` mm, in
the frame they are reached in, and no farther than ``max_distance`` mm from the reachable
workspace; commands must be finite and on the rails (:meth:`~tendonlab.rails.Rails.check`, the
same check :meth:`~tendonlab.robots.Robot.move` makes). Nothing moves before the whole batch of
targets has passed.

The workspace is judged by what knows it, in this order: the controller's own model or data
(:meth:`~tendonlab.control.Controller.workspace`), else the robot's model or data
(:meth:`~tendonlab.robots.Robot.reachable_surface`). A far-target limit with neither is refused
with a message that says how to go on. docs/guide/follow.md explains the rules.
"""

from __future__ import annotations

import math

import numpy as np

from tendonlab.control.base import Controller, ControllerError
from tendonlab.errors import RobotError
from tendonlab.frames import check_frames, frame_of
from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.reachability import DEFAULT_MAX_DISTANCE_MM, ReachableSurface, check_targets, refuse_far
from tendonlab.robots.base import Robot

__all__ = ["SafetyGate", "check_limit", "check_target_frame"]

#: What to do about targets in another frame than the robot (or model) they are reached on, by its frame.
TARGETS_FRAME_FIX = {
    "tracker": "make the targets in the tracker frame: from the robot's measured data (tendonlab trajectory circle "
               "--data FILE --out circle.csv) or its calibrated model (tendonlab trajectory circle --model cc:CALIBRATION.json "
               "--out circle.csv)",
    "base": "make the targets in the base frame: from the model (tendonlab trajectory circle --model cc --out circle.csv)",
}

#: Marks "take the controller's own limit" (its SPEC's ``nearest`` / ``max_distance``).
_CONTROLLER_LIMIT = object()


def check_limit(max_distance: float | None, what: str = "max_distance") -> float | None:
    """``max_distance`` (mm) if it is None (never refuse) or a number ``>= 0``; NaN, infinite or
    negative limits are refused: NaN would switch the check off.

    Examples
    --------
    >>> check_limit(10.0), check_limit(None)
    (10.0, None)
    >>> check_limit(float("nan"), "--max-distance")
    Traceback (most recent call last):
    ...
    ValueError: --max-distance nan: must be a finite number of mm >= 0 (or --nearest to never refuse)
    """
    if max_distance is None:
        return None
    value = float(max_distance)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{what} {max_distance}: must be a finite number of mm >= 0 (or --nearest to never refuse)")
    return value


def check_target_frame(frame: str | None, robot: Robot | ForwardMap) -> None:
    """Refuse targets declared in ``frame`` (None: not known, not checked) to be reached on
    ``robot`` (or a noise-free model; base frame when it names none) in another frame:
    :class:`~tendonlab.errors.FrameError` naming both frames and how to make targets in the
    robot's.

    Examples
    --------
    >>> from tendonlab import make_robot
    >>> check_target_frame("base", make_robot("cc"))        # passes
    >>> check_target_frame("tracker", make_robot("cc"))
    Traceback (most recent call last):
    ...
    tendonlab.errors.FrameError: the targets are in frame 'tracker' but robot cc measures in frame 'base'; ...
    """
    where = f"robot {robot.name} measures" if isinstance(robot, Robot) else f"the model ({type(robot).__name__}) is"
    expected = frame_of(robot, "base")
    check_frames(frame, expected, what="the targets are", against=where, fix=TARGETS_FRAME_FIX.get(expected, ""))


class SafetyGate:
    """The checks between ``controller`` and ``robot`` (a :class:`~tendonlab.robots.Robot`, a
    noise-free model with ``rails`` and ``forward``, or None: commands for the nominal robot).

    Built once per run: it refuses a controller made for other rails or another frame than the
    robot (:meth:`Controller.check_robot`), then :meth:`check_targets` refuses bad targets before
    anything moves and :meth:`check_command` every command. ``max_distance``: the far-target
    limit in mm (None: never refuse; default: the controller's own, set by its SPEC's
    ``nearest`` / ``max_distance``, else 10 mm). ``open_loop``: the commands answer targets in the
    controller's frame (``predict``), not the robot's (closed loop, ``reach``).

    Examples
    --------
    >>> from tendonlab import make_controller, make_robot
    >>> robot = make_robot("cc")
    >>> gate = SafetyGate(make_controller("cc"), robot)
    >>> gate.check_targets([[0.0, 14.49, 108.04]]).shape                       # (N, 3) mm
    (1, 3)
    >>> gate.check_targets([[0.0, 0.0, 300.0]])
    Traceback (most recent call last):
    ...
    tendonlab.errors.TargetError: cc: target row 0 [0.0, 0.0, 300.0] is 190.00 mm from the reachable workspace (limit 10 mm); ...
    >>> gate.check_command([2.0, 0.0, 11.0])
    Traceback (most recent call last):
    ...
    tendonlab.rails.RailError: command for cc: cable 3: 11 mm is above the rail maximum 10 mm
    """

    def __init__(self, controller: Controller, robot: Robot | ForwardMap | None = None, *,
                 max_distance=_CONTROLLER_LIMIT, open_loop: bool = False) -> None:
        if max_distance is _CONTROLLER_LIMIT:
            max_distance = getattr(controller, "max_distance", DEFAULT_MAX_DISTANCE_MM)
        self.controller = controller
        self.robot = robot
        self.max_distance = check_limit(max_distance)
        self.open_loop = open_loop
        self._workspace = None
        self._judged = False
        if isinstance(robot, Robot):
            controller.check_robot(robot)
            if open_loop:  # the commands answer targets in the controller's frame, an agent's too
                controller.check_frame(robot.frame, what=f"robot {robot.name} measures")
        elif robot is not None:
            if not isinstance(robot, ForwardMap):
                raise TypeError(f"robot must be a Robot or a kinematic model with rails and forward(d), got {type(robot).__name__}")
            controller.check_model(robot)
        self.rails = controller.rails if robot is None else robot.rails

    @property
    def name(self) -> str:
        """The robot's name (a model's class name; the controller's for the nominal robot)."""
        if isinstance(self.robot, Robot):
            return self.robot.name
        return self.controller.name if self.robot is None else type(self.robot).__name__

    def workspace(self):
        """The reachable workspace the targets are judged by, in the frame they are reached in:
        the controller's model or data, else the robot's model or data; None when neither knows
        it (a bench with a controller without a model). Anything with ``project(points)`` ``(N, 3)`` ->
        ``(N, 3)`` mm (a :class:`~tendonlab.kinematics.reachability.ReachableSurface`). Built on
        first use, then kept."""
        if not self._judged:
            target = None if self.open_loop else self.robot
            surface = self.controller.workspace(target)
            if surface is None and isinstance(self.robot, Robot):
                try:
                    surface = self.robot.reachable_surface()
                except RobotError:
                    surface = None
            elif surface is None and self.robot is not None:
                surface = ReachableSurface.of_map(self.robot)
            self._workspace, self._judged = surface, True
        return self._workspace

    def check_targets(self, points, *, frame: str | None = None, what: str = "target") -> np.ndarray:
        """``points`` ``(N, 3)`` mm (a ``(3,)`` point is one row) as checked targets: each finite
        (:func:`~tendonlab.kinematics.reachability.check_targets`), the frame they are declared in (``frame``; None: not known, not
        checked) that of the robot (closed loop) or the controller (open loop), and each within
        ``max_distance`` of the workspace (:meth:`workspace`). Raises before anything moves:
        :class:`~tendonlab.errors.TargetError`, :class:`~tendonlab.errors.FrameError`, or
        :class:`~tendonlab.control.ControllerError` when a limit is set and nothing knows the
        workspace."""
        pts = check_targets(points, what=what)
        self.check_frame(frame)
        if self.max_distance is None:
            return pts
        surface = self.workspace()
        if surface is None:
            raise ControllerError(
                f"{self.controller.name} on {self.name}: nothing knows the reachable workspace to judge the targets "
                "against (the controller has no model or data, the robot no model); pass --nearest (nearest=True) "
                "to send them unjudged, or use a controller with a model (cc:CAL.json, model:PATH)"
            )
        refuse_far(pts, surface.project(pts), self.max_distance, who=self.controller.name, what=what)
        return pts

    def check_frame(self, frame: str | None) -> None:
        """Refuse targets declared in ``frame`` (None: not known, not checked) when they are not in
        the frame they are reached in: the robot's in closed loop (:func:`check_target_frame`),
        the controller's in open loop."""
        if self.open_loop or self.robot is None:
            self.controller.check_frame(frame)
        else:
            check_target_frame(frame, self.robot)

    def check_command(self, d) -> np.ndarray:
        """``d`` ``(n,)`` or ``(N, n)`` mm as a float array if every value is finite and on the rails
        (:meth:`~tendonlab.rails.Rails.check`), else :class:`~tendonlab.rails.RailError` naming
        the row, the cable, the value and the limit."""
        return self.rails.check(d, what=f"command for {self.name}")
