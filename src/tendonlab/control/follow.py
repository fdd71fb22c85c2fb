"""Following targets with a controller: the one loop that runs a controller over targets.

:func:`follow` drives any :class:`~tendonlab.control.Controller` on any
:class:`~tendonlab.robots.Robot` through a trajectory (thesis Algorithm 9): for each target it
homes the robot, measures home, lets the controller reach the target (``controller.reach``: one
command for an open-loop controller, several for feedback or an agent) and records every command,
the steps taken, the final measured tip and, on simulated robots and data twins, the true
(noise-free) tip, kept apart from the measured one. ``continuous=True`` follows from point to
point without homing; ``frames=F`` makes every measurement the mean of ``F`` frames. Given a
noise-free kinematic model instead of a robot, it runs the same episodes as one batch
(``controller.reach_many``), for speed.

:class:`FollowResult` gives the errors (to the target, to its reachable projection, per axis),
a JSON form and the thesis's plots (Figs 6.10-6.15).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from tendonlab.atomic import begin_run, mark_complete, write_text
from tendonlab.control.base import Controller, Reach
from tendonlab.control.follow_plots import plot_errors, plot_path
from tendonlab.control.gate import SafetyGate
from tendonlab.data.tables import write_table
from tendonlab.errors import RobotError
from tendonlab.frames import frame_of
from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.metrics import error_stats
from tendonlab.progress import progress_iter
from tendonlab.robots.base import Robot
from tendonlab.tracking.base import check_frames
from tendonlab.trajectories import Trajectory

#: Trajectory metadata kept in a result's summary.
_TRAJECTORY_KEYS = ("kind", "source", "centre_mm", "radius_mm", "points", "height_mm", "plane_below_top_mm")

#: The files of a ``follow --out`` folder, listed in its ``complete`` marker.
FOLLOW_FILES = ("follow.csv", "summary.json", "points.json", "path.png", "errors.png")


@dataclass
class FollowResult:
    """What one following run gives, all mm: ``targets`` ``(N, 3)``, ``tips`` ``(N, 3)`` (final
    *measured* tips: what the tracker saw), ``home_tips`` ``(N, 3)`` (measured at home before each
    target; None when the robot was not homed), ``commands`` (a list of ``(k_i, n)`` arrays: every
    command sent for target i), ``projections`` ``(N, 3)`` (the nearest reachable point of each
    target) or None, ``steps`` ``(N,)`` (steps the controller took per target; by default the
    commands sent), ``true_tips`` ``(N, 3)`` (the *true*, noise-free final tips: simulated robots
    and data twins only) or None, and ``point_seconds`` ``(N,)`` (wall time per point, s: homing
    and reaching, or reaching alone when following continuously) or None.

    :attr:`measured_errors` and :attr:`true_errors` are kept apart everywhere: in the summary
    (``measured_error`` and ``true_error``), the JSON and the CSV. On a noisy tracker the measured
    error includes the tracker's noise; the true error is what the robot really did.

    Example::

        from tendonlab import ConstantCurvature, circle_from_model, follow, make_controller, make_robot
        with make_robot("sim:structure1", seed=0) as robot:
            result = follow(make_controller("cc", robot=robot), robot, circle_from_model(ConstantCurvature()))
        result.measured_errors            # (N,) mm, final measured tip to target (tracker noise included)
        result.true_errors                # (N,) mm, final noise-free tip to target
        result.summary()["true_error"]    # mean, p95, max mm and more, as a dict
    """

    targets: np.ndarray
    tips: np.ndarray
    home_tips: np.ndarray | None
    commands: list[np.ndarray]
    projections: np.ndarray | None = None
    controller: str = ""
    robot: str = ""
    seconds: float = 0.0
    metadata: dict = field(default_factory=dict)
    steps: np.ndarray | None = None
    true_tips: np.ndarray | None = None
    point_seconds: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.steps is None:
            self.steps = np.array([len(c) for c in self.commands], dtype=np.int64)

    @property
    def measured_errors(self) -> np.ndarray:
        """``(N,)`` mm: distance of the final *measured* tip to its target (the thesis's error)."""
        return np.linalg.norm(self.tips - self.targets, axis=1)

    @property
    def true_errors(self) -> np.ndarray | None:
        """``(N,)`` mm: distance of the *true* (noise-free) final tip to its target (None without one)."""
        return None if self.true_tips is None else np.linalg.norm(self.true_tips - self.targets, axis=1)

    @property
    def floor(self) -> np.ndarray | None:
        """``(N,)`` mm: distance of each target to the reachable workspace (no controller beats it)."""
        if self.projections is None:
            return None
        return np.linalg.norm(self.projections - self.targets, axis=1)

    @property
    def measured_errors_to_reachable(self) -> np.ndarray | None:
        """``(N,)`` mm: distance of the final measured tip to the target's reachable projection."""
        if self.projections is None:
            return None
        return np.linalg.norm(self.tips - self.projections, axis=1)

    def _error_summary(self, tips: np.ndarray) -> dict:
        """Error statistics of final tips ``tips`` ``(N, 3)`` mm against the targets (and their projections)."""
        e = np.linalg.norm(tips - self.targets, axis=1)
        deviation = np.abs(tips - self.targets)
        out = {
            **error_stats(e, quantiles=(0.95,)),
            "per_axis_mean_abs_mm": dict(zip("xyz", deviation.mean(axis=0).tolist())),
            "per_axis_max_abs_mm": dict(zip("xyz", deviation.max(axis=0).tolist())),
        }
        if self.projections is not None:
            r = error_stats(np.linalg.norm(tips - self.projections, axis=1))
            out.update({"reachable_mean_mm": r["mean_mm"], "reachable_max_mm": r["max_mm"], "reachable_min_mm": r["min_mm"],
                        "mean_above_floor_mm": float(e.mean() - self.floor.mean())})
        return out

    def summary(self, *, steps: bool = False) -> dict:
        """``measured_error`` (the final measured tips) and ``true_error`` (the noise-free tips, None
        on a robot without a ground truth): error statistics (mm, with p95), per-axis errors and,
        when the projections are known, the errors against them; the floor, moves per point,
        wall time (and per point); ``steps=True`` adds ``steps_mean`` and ``steps_max``."""
        out = {
            "controller": self.controller,
            "robot": self.robot,
            "points": int(len(self.targets)),
            "measured_error": self._error_summary(self.tips),
            "true_error": None if self.true_tips is None else self._error_summary(self.true_tips),
            "moves_per_point_mean": float(np.mean([len(c) for c in self.commands])),
            "seconds": round(self.seconds, 3),
        }
        if self.projections is not None:
            f = error_stats(self.floor)
            out.update({"floor_mean_mm": f["mean_mm"], "floor_max_mm": f["max_mm"]})
        if self.point_seconds is not None:
            out.update({"seconds_per_point_mean": float(self.point_seconds.mean()), "seconds_per_point_max": float(self.point_seconds.max())})
        if steps:
            out.update({"steps_mean": float(self.steps.mean()), "steps_max": int(self.steps.max())})
        return {**out, **self.metadata}

    def to_json(self) -> dict:
        """The summary and, per point, the target, every command sent, the final measured tip and
        its error, the true tip and its error (where known) and the wall time."""
        points = []
        measured, true = self.measured_errors, self.true_errors
        for i in range(len(self.targets)):
            p = {
                "target": self.targets[i].tolist(),
                "commands": self.commands[i].tolist(),
                "measured_tip": self.tips[i].tolist(),
                "measured_error_mm": float(measured[i]),
            }
            if true is not None:
                p.update({"true_tip": self.true_tips[i].tolist(), "true_error_mm": float(true[i])})
            if self.home_tips is not None:
                p["home_tip"] = self.home_tips[i].tolist()
            if self.projections is not None:
                p["reachable_target"] = self.projections[i].tolist()
                p["floor_mm"] = float(self.floor[i])
            if self.point_seconds is not None:
                p["seconds"] = float(self.point_seconds[i])
            points.append(p)
        return {"summary": self.summary(), "points": points}

    def save(self, out) -> dict:
        """Write ``follow.csv`` (per point), ``summary.json``, ``points.json`` and the two plots
        to the folder ``out``, each file atomically, then the ``complete`` marker
        (:mod:`tendonlab.atomic`); returns the summary."""
        out = begin_run(out)
        n = self.commands[0].shape[1] if self.commands else 3
        final = np.array([c[-1] for c in self.commands])
        cols = ["tx", "ty", "tz", "x", "y", "z"] + [f"d{i + 1}" for i in range(n)] + ["moves", "measured_error_mm"]
        values = [self.targets, self.tips, final, np.array([[len(c)] for c in self.commands]), self.measured_errors[:, None]]
        if self.true_tips is not None:
            cols += ["true_x", "true_y", "true_z", "true_error_mm"]
            values += [self.true_tips, self.true_errors[:, None]]
        if self.projections is not None:
            cols += ["px", "py", "pz", "floor_mm"]
            values += [self.projections, self.floor[:, None]]
        if self.point_seconds is not None:
            cols += ["seconds"]
            values += [self.point_seconds[:, None]]
        write_table(out / "follow.csv", np.column_stack(values), cols)
        write_text(out / "summary.json", json.dumps(self.summary(), indent=2) + "\n")
        write_text(out / "points.json", json.dumps(self.to_json()["points"]) + "\n")
        plot_path(self, out / "path.png")
        plot_errors(self, out / "errors.png")
        mark_complete(out, FOLLOW_FILES)
        return self.summary()


def follow(controller: Controller, robot: Robot | ForwardMap, trajectory: Trajectory | np.ndarray, *,
           surface: ReachableSurface | str | None = None, progress: bool | str = False, continuous: bool = False,
           frames: int | None = None, on_target: Callable[[int, Reach], None] | None = None) -> FollowResult:
    """Follow ``trajectory`` (a :class:`~tendonlab.trajectories.Trajectory` or ``(N, 3)`` mm).

    On a :class:`~tendonlab.robots.Robot`, for each target (Algorithm 9): ``robot.home()`` and
    measure home, ``controller.reach(robot, target, frames=frames)`` (every command goes through
    ``Robot.move``; every measurement is the mean of ``frames`` tracker frames, None: the robot's
    default), keep the commands, steps, final measured tip, ``robot.true_tip()`` and the wall time
    of the point; home at the end. ``continuous=True``: never home; each target is reached from
    where the last one left the robot (backlash and all), and the robot stays at the last one.

    On a noise-free kinematic model (an object with ``rails`` and ``forward``, not a Robot): the
    same episodes from home, as one batch, ``controller.reach_many(model, targets)``; only the
    final command of each target is kept. ``surface``: a
    :class:`~tendonlab.kinematics.reachability.ReachableSurface` to judge the targets against
    (``"auto"`` for the robot's ``reachable_surface()``; None for none). ``progress``: a
    progress bar over the targets on a robot (a string: the bar's label). ``on_target(i, reach)``:
    called on a robot after target ``i`` is reached (a live view's progress); what it raises
    ends the run.

    Refused before anything moves, by the one safety gate (:class:`~tendonlab.control.gate.SafetyGate`):
    a controller for other rails or another frame than the robot or model, a trajectory whose
    metadata names another frame than the robot's or model's (:class:`~tendonlab.errors.FrameError`,
    naming both frames and the fix), a target that is not finite or farther than the controller's
    ``max_distance`` from the workspace (:class:`~tendonlab.errors.TargetError`). ``surface="auto"``
    judges the floor by the robot's reachable set, or on a bench by the controller's model.

    Example::

        from tendonlab import ConstantCurvature, circle_from_model, make_controller, make_robot
        circle = circle_from_model(ConstantCurvature())
        with make_robot("sim:structure1", seed=0) as robot:
            result = follow(make_controller("cc", robot=robot), robot, circle, surface="auto")
            moving = follow(make_controller("cc", robot=robot), robot, circle, continuous=True, frames=16)
        result.summary()["measured_error"]["mean_mm"], moving.summary()["true_error"]["mean_mm"]
    """
    on_robot = isinstance(robot, Robot)
    if on_robot and frames is not None:
        check_frames(frames, f"follow on {robot.name}")
    elif not on_robot and isinstance(robot, ForwardMap) and (continuous or frames is not None):
        raise ValueError("follow on a noise-free model runs every episode from home and measures nothing: "
                         "continuous and frames need a Robot (e.g. make_robot('cc'))")
    if isinstance(surface, str) and surface != "auto":
        raise ValueError(f"surface must be a ReachableSurface, 'auto' or None, got {surface!r}")
    if surface == "auto" and not on_robot:
        raise ValueError("surface='auto' needs a Robot; pass a ReachableSurface to follow on a model")
    # The one gate: the controller fits the robot, every target is finite, in the robot's frame and
    # near the workspace, all before anything moves.
    gate = SafetyGate(controller, robot)
    points = trajectory.points if isinstance(trajectory, Trajectory) else trajectory
    targets = gate.check_targets(points, frame=frame_of(trajectory))
    if isinstance(surface, str):
        surface = _floor_surface(robot, gate)
    batched = None
    if on_robot and on_target is None and type(controller).reach is Controller.reach:
        batched = _follow_batched(controller, robot, targets, gate, continuous=continuous, frames=frames)
    if batched is not None:
        result = batched
    elif on_robot:
        result = _follow_robot(controller, robot, targets, progress=progress, continuous=continuous, frames=frames,
                               on_target=on_target)
    else:
        result = _follow_model(controller, robot, targets)
    if surface is not None:
        result.projections = surface.project(targets)
    if isinstance(trajectory, Trajectory):
        result.metadata["trajectory"] = {k: v for k, v in trajectory.metadata.items() if k in _TRAJECTORY_KEYS}
    return result


def _floor_surface(robot: Robot, gate: SafetyGate):
    """What the floor is judged by: the robot's own reachable set when it knows one (a model,
    measured data), else the gate's workspace (a bench: the controller's model), else none."""
    try:
        return robot.reachable_surface()
    except RobotError:
        return gate.workspace()


def _follow_robot(controller: Controller, robot: Robot, targets: np.ndarray, *, progress: bool | str, continuous: bool,
                  frames: int | None, on_target: Callable[[int, Reach], None] | None = None) -> FollowResult:
    """The loop of :func:`follow` on a robot; ``targets`` ``(N, 3)`` mm, checked."""
    tips = np.empty_like(targets)
    homes = None if continuous else np.empty_like(targets)
    true_tips: np.ndarray | None = np.empty_like(targets)
    steps = np.zeros(len(targets), dtype=np.int64)
    point_seconds = np.zeros(len(targets))
    commands: list[np.ndarray] = []
    label = progress if isinstance(progress, str) else f"follow on {robot.name}"
    iterator = progress_iter(range(len(targets)), desc=label, unit="point", enabled=bool(progress))
    started = time.perf_counter()
    for i in iterator:
        began = time.perf_counter()
        if not continuous:
            robot.home()
            homes[i] = robot.measure(frames=frames)
        reach = controller.reach(robot, targets[i], frames=frames)
        point_seconds[i] = time.perf_counter() - began
        commands.append(np.atleast_2d(np.asarray(reach.commands, dtype=float)))
        tips[i] = reach.tip
        steps[i] = reach.steps
        true = robot.true_tip()
        if true is None:
            true_tips = None
        elif true_tips is not None:
            true_tips[i] = true
        if on_target is not None:
            on_target(i, reach)
    seconds = time.perf_counter() - started
    if not continuous:
        robot.home()
    metadata = {
        "frame": robot.frame,
        "mode": "continuous" if continuous else "homing before each point",
        "frames_per_measurement": robot.default_frames if frames is None else int(frames),
        "tracker_noise_std_mm": robot.noise_std,
    }
    return FollowResult(
        targets, tips, homes, commands,
        controller=controller.name,
        robot=robot.name,
        seconds=seconds, steps=steps, true_tips=true_tips, point_seconds=point_seconds, metadata=metadata,
    )


def _follow_batched(controller: Controller, robot: Robot, targets: np.ndarray, gate: SafetyGate, *, continuous: bool,
                    frames: int | None) -> FollowResult | None:
    """The loop of :func:`follow` as one batch, for an open-loop controller on a robot whose tip
    depends on the command alone (:meth:`~tendonlab.robots.Robot.measure_many`: a noise-free
    model, a deterministic twin): the same commands and tips as homing, moving and measuring
    each point; None (nothing moved) on a robot that cannot."""
    started = time.perf_counter()
    home = robot.measure_many(np.zeros((1, robot.n_cables)))  # None: this robot cannot batch; nothing moved
    if home is None:
        return None
    commands = gate.check_command(controller.predict(targets))
    tips = robot.measure_many(commands)
    seconds = time.perf_counter() - started
    if not continuous:
        robot.home()
    metadata = {
        "frame": robot.frame,
        "mode": ("continuous" if continuous else "homing before each point") + ", batched on the robot's model",
        "frames_per_measurement": robot.default_frames if frames is None else int(frames),
        "tracker_noise_std_mm": robot.noise_std,
    }
    return FollowResult(
        targets, tips, None if continuous else np.tile(home, (len(targets), 1)), [c[None, :] for c in commands],
        controller=controller.name, robot=robot.name, seconds=seconds, steps=np.ones(len(targets), dtype=np.int64),
        true_tips=tips.copy(), point_seconds=np.full(len(targets), seconds / max(len(targets), 1)), metadata=metadata,
    )


def _follow_model(controller: Controller, model: ForwardMap, targets: np.ndarray) -> FollowResult:
    """The batched episodes of :func:`follow` on a noise-free model; ``targets`` ``(N, 3)`` mm."""
    started = time.perf_counter()
    batch = controller.reach_many(model, targets)
    home = np.tile(np.asarray(model.forward(np.zeros(model.rails.n_cables)), dtype=float), (len(targets), 1))
    return FollowResult(
        targets, batch.tips, home, [c[None, :] for c in batch.commands],
        controller=controller.name,
        robot=f"{type(model).__name__} (batched)", seconds=time.perf_counter() - started,
        metadata={"frame": frame_of(model, "base"), "rollout": "batched on the model"},
        steps=np.asarray(batch.steps, dtype=np.int64), true_tips=batch.tips.copy(),
    )
