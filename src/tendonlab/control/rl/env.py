"""The reaching MDP as a Gymnasium environment on any :class:`~tendonlab.robots.base.Robot`.

Each step sends one command through :meth:`Robot.move` (which checks the rails) and reads the
tip with :meth:`Robot.measure`, so the same environment runs on the constant-curvature model,
the simulated structures, the data twin or the bench. For fast training on a model, see
:class:`tendonlab.control.rl.vec_env.ModelVecEnv` (the same :class:`ReachTask`, batched).

Registered ids (``gymnasium.make``, see :mod:`tendonlab.gym_plugin`): ``tendonlab/ThesisReach-v0``
(the thesis's MDP, one fixed target, 400 steps) and ``tendonlab/GoalReach-v0`` (goal-conditioned,
targets across the workspace, 100 steps). Keyword arguments of ``make`` go to :class:`ReachEnv`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from tendonlab.control.rl.mdp import ReachTask, workspace_delta_max
from tendonlab.control.rl.targets import FixedTarget, ReachableTargets, TargetSampler
from tendonlab.errors import TargetError
from tendonlab.gym_plugin import ENVS
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.base import BackboneModel, ForwardMap
from tendonlab.kinematics.reachability import check_targets
from tendonlab.plotting import ReachPicture
from tendonlab.robots import make_robot
from tendonlab.robots.base import Robot

#: The thesis does not say where its one training target was; we use the model's tip at
#: displacements (8, 0, 0) mm, one of the six points that define Algorithm 7's circle.
THESIS_TARGET_COMMAND_MM = (8.0, 0.0, 0.0)


def thesis_target(model: ForwardMap | None = None) -> np.ndarray:
    """The fixed training target ``(3,)`` mm of the thesis preset, in the base frame of ``model``
    (default the nominal constant-curvature model).

    Examples
    --------
    >>> np.round(thesis_target(), 2)                                    # the tip at (8, 0, 0) mm
    array([ 0.  , 52.02, 88.11])
    """
    model = model if model is not None else ConstantCurvature()
    return np.asarray(model.forward(np.asarray(THESIS_TARGET_COMMAND_MM)), dtype=float)


def base_frame_model(robot: Robot) -> ForwardMap | None:
    """The noise-free map behind a robot that measures in the base frame (the agent's), else None.

    Examples
    --------
    >>> from tendonlab import make_robot
    >>> type(base_frame_model(make_robot("cc"))).__name__
    'ConstantCurvature'
    """
    return robot.model if robot.frame == "base" else None


class ReachEnv(gym.Env):
    """Reach a target from the robot's home with the actions of a :class:`ReachTask`.

    ``gymnasium.make("tendonlab/GoalReach-v0", robot="sim:structure1")`` builds one (keyword
    arguments of ``make`` come here); the registered ``max_episode_steps`` is the default task's
    ``max_steps``: pass ``max_episode_steps=`` to ``make`` with a task of another length.

    Parameters
    ----------
    robot
        Any Robot, or a robot SPEC string (``"sim:structure1"``, ``"cc"``, ``"twin:PATH"``;
        :func:`~tendonlab.robots.make_robot`); default ``"cc"``, the noise-free
        constant-curvature model.
    task
        A :class:`ReachTask`, or ``"thesis"`` / ``"goal"`` for the defaults of each.
    targets
        A :class:`TargetSampler`; default: the thesis's fixed target for ``thesis``, random
        reachable targets of the model for ``goal``. ``reset(options={"target": xyz})`` overrides.
    frame_rotation
        ``(3, 3)`` rotation from the agent's frame (the model's base frame) to the frame the robot
        measures in; errors are rotated back, ``R.T @ (target - tip)``. Identity by default.
    render_mode
        ``None`` or ``"rgb_array"``: :meth:`render` returns an ``(H, W, 3)`` uint8 picture of the
        backbone (the model's, at the current command, for base-frame robots with one), the
        target and the measured tip, seen from the side (x-z) and from above (x-y).
    dict_observation
        ``True`` for the goal-conditioned observation of Gymnasium's goal environments (and SB3's
        ``HerReplayBuffer``): a dict of ``observation`` (the displacements scaled to [-1, 1]),
        ``achieved_goal`` (the tip) and ``desired_goal`` (the target), both ``(3,)`` mm in the
        agent's frame, with ``compute_reward`` (:meth:`_compute_reward`). Goal task only, with steps that do not shrink
        near the target (``task="goal"`` then means ``ReachTask.goal(shrink_min=1.0)``).
    robot_options
        Options of :func:`~tendonlab.robots.make_robot` for a SPEC string, e.g. ``{"seed": 0}``
        for a simulated robot's reproducible noise.

    Examples
    --------
    >>> env = ReachEnv("cc", task="goal", dict_observation=True)
    >>> obs, info = env.reset(seed=0)
    >>> sorted(obs), obs["desired_goal"].shape                  # the target, (3,) mm
    (['achieved_goal', 'desired_goal', 'observation'], (3,))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> bool(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward)
    True
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        robot: Robot | str | None = None,
        task: ReachTask | str = "thesis",
        targets: TargetSampler | None = None,
        *,
        frame_rotation=None,
        render_mode: str | None = None,
        dict_observation: bool = False,
        robot_options: dict | None = None,
    ) -> None:
        if robot is None or isinstance(robot, str):
            robot = make_robot(robot or "cc", **(robot_options or {}))
        elif not isinstance(robot, Robot):
            raise TypeError(f"robot must be a Robot or a robot SPEC string, got {type(robot).__name__}")
        self.robot = robot
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: choose None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.dict_observation = bool(dict_observation)
        if self.dict_observation:
            self.compute_reward = self._compute_reward
        if isinstance(task, str):
            task = ReachTask.named(task, goal_conditioned=self.dict_observation)
        if self.dict_observation:
            task.check_goal_conditioned()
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
        self.observation_space = task.goal_observation_space() if self.dict_observation else task.observation_space
        self.start = np.zeros(task.n_cables)
        self._delta_max_cache: dict[tuple, float] = {}
        self.target = np.zeros(3)
        self.command = self.start.copy()
        self.tip = np.zeros(3)
        self.steps = 0
        self._figure = None

    # ----------------------------------------------------------------------- helpers
    def _error(self) -> np.ndarray:
        return (self.target - self.tip) @ self.frame_rotation  # = R.T @ (target - tip)

    def _obs(self):
        if self.dict_observation:
            R = self.frame_rotation  # goals in the agent's frame: R.T @ p
            obs = self.task.observe_goals((self.tip @ R)[None, :], (self.target @ R)[None, :], self.command[None, :])
            return {k: v[0] for k, v in obs.items()}
        return self.task.observe(self._error()[None, :], self.command[None, :])[0]

    def _info(self, blocked: bool = False) -> dict:
        return {
            "target": self.target.copy(),
            "tip": self.tip.copy(),
            "command": self.command.copy(),
            "distance": float(np.linalg.norm(self.target - self.tip)),
            "is_success": bool(np.linalg.norm(self.target - self.tip) < self.task.reached_mm),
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
        measure; with ``seed`` the robot is reseeded too (:meth:`Robot.reseed`); returns the observation and the info dict (target, tip, command, distance mm)."""
        super().reset(seed=seed)
        if seed is not None:  # a seeded episode is reproducible: the robot starts afresh too
            self.robot.reseed(seed)
        options = options or {}
        if "target" in options:
            # The one check of a target's numbers (a copy: the caller may reuse its array).
            target = check_targets(np.array(options["target"], dtype=float).reshape(-1), what="reset option target")
            if len(target) != 1:
                raise TargetError(f"reset option target must be one point (3,) mm, got {options['target']}")
            target = target[0]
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
        obs = self._obs()
        reward = float(reward[0])
        if self.dict_observation:  # the same number as compute_reward of the observed goals, to the bit
            reward = float(self._compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        return obs, reward, bool(terminated[0]), bool(truncated[0]), self._info(bool(blocked[0]))


    def _compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        """The reward of reaching ``achieved_goal`` when ``desired_goal`` was asked: both ``(3,)``
        or ``(N, 3)`` mm -> a float or ``(N,)``; the goal task's reward of their distance (what
        SB3's ``HerReplayBuffer`` calls with relabelled goals). ``info`` is not used.

        It is the env's ``compute_reward`` with ``dict_observation=True`` only: SB3 and Gymnasium
        take an env with a ``compute_reward`` for a goal env with a dict observation.
        Example: ``env.compute_reward(np.zeros((2, 3)), np.ones((2, 3)), None)``.
        """
        diff = np.asarray(desired_goal, dtype=float) - np.asarray(achieved_goal, dtype=float)
        return self.task.goal_reward(np.linalg.norm(diff, axis=-1))

    def render(self):
        """``(H, W, 3)`` uint8 picture of the episode (``render_mode="rgb_array"``): the backbone,
        the target and the tip, side view (x-z) and top view (x-y), mm; None without a render mode."""
        if self.render_mode is None:
            return None
        if self._figure is None:
            self._figure = ReachPicture()
        backbone = None
        model = self._workspace
        if isinstance(model, BackboneModel):
            backbone = np.asarray(model.backbone(self.command, points=20), dtype=float)
        return self._figure.draw(backbone, self.tip, self.target, title=f"{self.robot.name}, step {self.steps}")

    def close(self) -> None:
        """Release the picture of :meth:`render` (the robot is the caller's to close)."""
        self._figure = None


#: Task kind -> Gymnasium id (registered by :mod:`tendonlab.gym_plugin`).
ENV_IDS = {kwargs["task"]: env_id for env_id, (_, kwargs, _) in ENVS.items()}
