"""The reaching MDP as a Gymnasium environment on any :class:`~tendonlab.robots.base.Robot`.

Each step sends one command through :meth:`Robot.move` (which checks the rails) and reads the
tip with :meth:`Robot.measure`, so the same environment runs on the constant-curvature model,
the simulated structures, the data twin or the bench. For fast training on a model, see
:class:`tendonlab.control.rl.vec_env.ModelVecEnv` (the same :class:`ReachTask`, batched).

Registered ids (``gymnasium.make``): ``tendonlab/ThesisReach-v0`` (the thesis's MDP, one fixed
target) and ``tendonlab/GoalReach-v0`` (goal-conditioned, targets across the workspace).
Keyword arguments of ``make`` go to :class:`ReachEnv`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from tendonlab.control.rl.mdp import ReachTask, workspace_delta_max
from tendonlab.control.rl.targets import FixedTarget, ReachableTargets, TargetSampler
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.base import ForwardMap
from tendonlab.robots import make_robot
from tendonlab.robots.base import Robot

#: The thesis does not say where its one training target was; we use the model's tip at
#: displacements (8, 0, 0) mm, one of the six points that define Algorithm 7's circle.
THESIS_TARGET_COMMAND_MM = (8.0, 0.0, 0.0)


def thesis_target(model: ForwardMap | None = None) -> np.ndarray:
    """The fixed training target ``(3,)`` mm of the thesis preset, in the base frame of ``model``
    (default the nominal constant-curvature model)."""
    model = model if model is not None else ConstantCurvature()
    return np.asarray(model.forward(np.asarray(THESIS_TARGET_COMMAND_MM)), dtype=float)


def base_frame_model(robot: Robot) -> ForwardMap | None:
    """The noise-free map behind a robot that measures in the base frame (the agent's), else None."""
    return robot.model if robot.frame == "base" else None


class ReachEnv(gym.Env):
    """Reach a target from the robot's home with the actions of a :class:`ReachTask`.

    Parameters
    ----------
    robot
        Any Robot; default ``make_robot("cc")``, the noise-free constant-curvature model.
    task
        A :class:`ReachTask`, or ``"thesis"`` / ``"goal"`` for the defaults of each.
    targets
        A :class:`TargetSampler`; default: the thesis's fixed target for ``thesis``, random
        reachable targets of the model for ``goal``. ``reset(options={"target": xyz})`` overrides.
    frame_rotation
        ``(3, 3)`` rotation from the agent's frame (the model's base frame) to the frame the robot
        measures in; errors are rotated back, ``R.T @ (target - tip)``. Identity by default.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        robot: Robot | None = None,
        task: ReachTask | str = "thesis",
        targets: TargetSampler | None = None,
        *,
        frame_rotation=None,
    ) -> None:
        self.robot = robot if robot is not None else make_robot("cc")
        if isinstance(task, str):
            task = ReachTask.thesis() if task == "thesis" else ReachTask.goal() if task == "goal" else ReachTask(kind=task)
        if task.rails != self.robot.rails:
            raise ValueError(f"task rails {task.rails} do not match robot {self.robot.name} rails {self.robot.rails}")
        self.task = task
        model = base_frame_model(self.robot)
        if targets is None:
            if task.kind == "thesis":
                targets = FixedTarget(tuple(thesis_target(model)))
            else:
                if model is None:
                    raise ValueError(f"robot {self.robot.name} has no model in its frame: pass targets=")
                targets = ReachableTargets(model, task.n_cables, task.max_displacement)
        self.targets = targets
        R = np.eye(3) if frame_rotation is None else np.asarray(frame_rotation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError(f"frame_rotation must be a 3x3 rotation matrix, got {R.tolist()}")
        self.frame_rotation = R
        self._workspace = model
        self.action_space = task.action_space
        self.observation_space = task.observation_space
        self.start = np.zeros(task.n_cables)
        self._delta_max_cache: dict[tuple, float] = {}
        self.target = np.zeros(3)
        self.command = self.start.copy()
        self.tip = np.zeros(3)
        self.steps = 0

    # ----------------------------------------------------------------------- helpers
    def _error(self) -> np.ndarray:
        return (self.target - self.tip) @ self.frame_rotation  # = R.T @ (target - tip)

    def _obs(self) -> np.ndarray:
        return self.task.observe(self._error()[None, :], self.command[None, :])[0]

    def _info(self, blocked: bool = False) -> dict:
        return {
            "target": self.target.copy(),
            "tip": self.tip.copy(),
            "command": self.command.copy(),
            "distance": float(np.linalg.norm(self.target - self.tip)),
            "blocked": bool(blocked),
            "steps": self.steps,
        }

    def _delta_max(self) -> float:
        if self._workspace is None:
            return self.task.delta_max
        key = tuple(np.round(self.target, 9))
        if key not in self._delta_max_cache:
            if len(self._delta_max_cache) > 4096:
                self._delta_max_cache.clear()
            self._delta_max_cache[key] = workspace_delta_max(self._workspace, self.target, self.task.rails)
        return self._delta_max_cache[key]

    # ---------------------------------------------------------------------- gymnasium
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: draw a target (or ``options["target"]``, ``(3,)`` mm), home the robot,
        measure; returns the observation and the info dict (target, tip, command, distance mm)."""
        super().reset(seed=seed)
        options = options or {}
        if "target" in options:
            target = np.array(options["target"], dtype=float)  # a copy: the caller may reuse its array
            if target.shape != (3,) or not np.isfinite(target).all():
                raise ValueError(f"reset option target must be 3 finite coordinates in mm, got {options['target']}")
        else:
            target = self.targets.sample(self.np_random, 1)[0]
        self.target = target
        self.robot.home()
        self.command = self.robot.position
        if np.any(self.start != self.command):
            self.command = self.robot.move(self.start)
        self.tip = np.asarray(self.robot.measure(), dtype=float)
        self.steps = 0
        self._prev_dist = float(np.linalg.norm(self.target - self.tip))
        return self._obs(), self._info()

    def step(self, action):
        """Apply one action (an index or ``(n,)`` in [-1, 1], per the task), measure; returns
        observation, reward, terminated, truncated and the info dict."""
        delta = self.task.deltas(np.asarray(action)[None, ...], self._error()[None, :])
        new, blocked = self.task.apply(self.command[None, :], delta)
        if not blocked[0]:
            self.command = self.robot.move(new[0])
        self.tip = np.asarray(self.robot.measure(), dtype=float)
        self.steps += 1
        dist = np.array([np.linalg.norm(self.target - self.tip)])
        reward, terminated, truncated = self.task.rewards(
            dist,
            np.array([self._prev_dist]),
            np.array([np.array_equal(self.command, self.start)]),
            np.array([self.steps >= self.task.max_steps]),
            delta_max=np.array([self._delta_max()]) if self.task.kind == "thesis" else None,
        )
        self._prev_dist = float(dist[0])
        return self._obs(), float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info(bool(blocked[0]))


ENV_IDS = {"thesis": "tendonlab/ThesisReach-v0", "goal": "tendonlab/GoalReach-v0"}


def _make_thesis(**kw) -> ReachEnv:
    return ReachEnv(task=kw.pop("task", "thesis"), **kw)


def _make_goal(**kw) -> ReachEnv:
    return ReachEnv(task=kw.pop("task", "goal"), **kw)


def register_envs() -> None:
    """Register the environment ids with Gymnasium (idempotent)."""
    registry = gym.envs.registration.registry
    if ENV_IDS["thesis"] not in registry:
        gym.register(ENV_IDS["thesis"], entry_point=_make_thesis, disable_env_checker=True)
    if ENV_IDS["goal"] not in registry:
        gym.register(ENV_IDS["goal"], entry_point=_make_goal, disable_env_checker=True)
