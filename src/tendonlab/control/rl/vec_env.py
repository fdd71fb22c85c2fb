"""The reaching MDP on a kinematic model, batched: ``n_envs`` episodes in one numpy step.

Stable-Baselines3 trains from a ``VecEnv``; stepping a Python ``gym.Env`` per episode costs far
more than the model itself, so for model-based (noise-free) robots the episodes are stepped
together: one ``model.forward`` of ``(n_envs, n)`` commands per step. The MDP is the same
:class:`~tendonlab.control.rl.mdp.ReachTask` as :class:`~tendonlab.control.rl.env.ReachEnv`
(tested step for step against it). Finished episodes reset automatically, with SB3's
``terminal_observation`` and ``TimeLimit.truncated`` in their info.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from tendonlab.control.rl.env import thesis_target
from tendonlab.control.rl.mdp import ReachTask
from tendonlab.control.rl.targets import FixedTarget, ReachableTargets, TargetSampler
from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots.spec import model_for


class ModelVecEnv(VecEnv):
    """``n_envs`` reaching episodes on ``model`` (a forward map, batched: ``(n_envs, n)`` mm ->
    ``(n_envs, 3)`` mm), from home (all zero), with targets from ``targets``.

    ``dict_observation=True`` gives the goal-conditioned dict observation of
    :class:`~tendonlab.control.rl.env.ReachEnv` (``observation``, ``achieved_goal``,
    ``desired_goal``) and :meth:`compute_reward`, for SB3's ``HerReplayBuffer``. Build one with
    :func:`make_vec_env`.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature
    >>> from tendonlab.control.rl.mdp import ReachTask
    >>> from tendonlab.control.rl.targets import ReachableTargets
    >>> env = ModelVecEnv(ConstantCurvature(), ReachTask.goal(), ReachableTargets(ConstantCurvature()), n_envs=4, seed=0)
    >>> env.reset().shape                                                  # (n_envs, 9) observations
    (4, 9)
    >>> obs, rewards, dones, infos = env.step(np.zeros((4, 3), dtype=np.float32))
    >>> obs.shape, rewards.shape, dones
    ((4, 9), (4,), array([False, False, False, False]))
    """

    def __init__(
        self,
        model: ForwardMap,
        task: ReachTask,
        targets: TargetSampler,
        n_envs: int = 8,
        seed: int | None = None,
        *,
        dict_observation: bool = False,
    ) -> None:
        if n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs}")
        if model.rails != task.rails:
            raise ValueError(f"task rails {task.rails} do not match the model's {model.rails}")
        self.dict_observation = bool(dict_observation)
        if self.dict_observation:
            task.check_goal_conditioned()
        self.render_mode = None  # SB3 asks every VecEnv for it
        space = task.goal_observation_space() if self.dict_observation else task.observation_space
        super().__init__(n_envs, space, task.action_space)
        self.model = model
        self.task = task
        self.targets = targets
        self._rng = np.random.default_rng(seed)
        n = task.n_cables
        self.start = np.zeros(n)
        self._home_tip = np.asarray(model.forward(self.start[None, :]), dtype=float)[0]
        self.command = np.zeros((n_envs, n))
        self.target = np.zeros((n_envs, 3))
        self.tip = np.zeros((n_envs, 3))
        self.steps = np.zeros(n_envs, dtype=np.int64)
        self._prev = np.zeros(n_envs)
        self._dmax = np.full(n_envs, task.delta_max)
        self._grid_tips = None
        self._actions = None

    # ------------------------------------------------------------------------ internals
    def _delta_max(self, targets: np.ndarray) -> np.ndarray:
        if self.task.kind != "thesis":
            return np.full(len(targets), self.task.delta_max)
        if self._grid_tips is None:

            grid = action_grid(self.task.n_cables, 1.0, self.task.max_displacement, canonical=False)
            self._grid_tips = np.asarray(self.model.forward(grid), dtype=float)
        diff = self._grid_tips[None, :, :] - targets[:, None, :]
        return np.sqrt((diff * diff).sum(axis=2)).max(axis=1)

    def _reset_rows(self, rows: np.ndarray) -> None:
        k = len(rows)
        if k == 0:
            return
        self.target[rows] = self.targets.sample(self._rng, k)
        self.command[rows] = self.start
        self.tip[rows] = self._home_tip
        self.steps[rows] = 0
        self._prev[rows] = np.linalg.norm(self.target[rows] - self.tip[rows], axis=1)
        self._dmax[rows] = self._delta_max(self.target[rows])

    def _obs(self):
        if self.dict_observation:
            return self.task.observe_goals(self.tip, self.target, self.command)
        return self.task.observe(self.target - self.tip, self.command)

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        """The goal task's reward of reaching ``achieved_goal`` for ``desired_goal`` (``(N, 3)``
        mm each) -> ``(N,)``: what ``HerReplayBuffer`` calls through :meth:`env_method`."""
        diff = np.asarray(desired_goal, dtype=float) - np.asarray(achieved_goal, dtype=float)
        return self.task.goal_reward(np.linalg.norm(diff, axis=-1))

    # ---------------------------------------------------------------------------- VecEnv
    def reset(self):
        """Start every episode afresh; observations ``(n_envs, k)`` float32."""
        if self._seeds[0] is not None:
            self._rng = np.random.default_rng(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        self._reset_rows(np.arange(self.num_envs))
        return self._obs()

    def step_async(self, actions: np.ndarray) -> None:
        """Keep the batch of actions for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self):
        """One step of every episode: observations ``(n_envs, k)``, rewards ``(n_envs,)``, dones
        ``(n_envs,)`` and one info dict per episode (finished ones reset at once)."""
        task = self.task
        delta = task.deltas(self._actions, self.target - self.tip)
        self.command, blocked = task.apply(self.command, delta)
        self.tip = np.asarray(self.model.forward(self.command), dtype=float).reshape(self.num_envs, 3)
        self.steps += 1
        dist = np.linalg.norm(self.target - self.tip, axis=1)
        at_start = np.all(self.command == self.start, axis=1)
        reward, terminated, truncated = task.rewards(
            dist, self._prev, at_start, self.steps >= task.max_steps, delta_max=self._dmax
        )
        self._prev = dist
        obs = self._obs()
        done = terminated | truncated
        infos = [
            {"distance": float(dist[i]), "blocked": bool(blocked[i]), "is_success": bool(dist[i] < task.reached_mm)}
            for i in range(self.num_envs)
        ]
        rows = np.flatnonzero(done)
        for i in rows:
            infos[i]["terminal_observation"] = _row_of(obs, i)
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if len(rows):
            self._reset_rows(rows)
            fresh = self._obs()
            if self.dict_observation:
                for key in obs:
                    obs[key][rows] = fresh[key][rows]
            else:
                obs[rows] = fresh[rows]
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        """Nothing to release: the episodes are arrays."""
        pass

    def get_attr(self, attr_name, indices=None):
        """The attribute ``attr_name`` of this one object, once per requested episode."""
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        """Set ``attr_name`` on this object (shared by all episodes)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Call ``method_name`` on this object, once per requested episode."""
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        """False for every episode: no Gymnasium wrappers here."""
        return [False for _ in self._get_indices(indices)]


def _row_of(obs, i: int):
    """Observation ``i`` of a batch (an array, or a dict of arrays), copied."""
    if isinstance(obs, dict):
        return {key: value[i].copy() for key, value in obs.items()}
    return obs[i].copy()


def make_vec_env(
    model: ForwardMap | str = "cc",
    task: ReachTask | str = "goal",
    targets: TargetSampler | None = None,
    *,
    n_envs: int = 8,
    seed: int | None = None,
    dict_observation: bool = False,
) -> ModelVecEnv:
    """The batched model environment: ``n_envs`` episodes of ``task`` on a noise-free forward map,
    stepped as one numpy batch (an SB3 ``VecEnv``, far faster than one Gymnasium env per episode).

    ``model``: a forward map (``(N, n)`` mm -> ``(N, 3)`` mm) or a robot SPEC string whose
    noise-free map is used (``"cc"``, ``"sim:structure2"``, ``"twin:PATH"``;
    :func:`~tendonlab.robots.spec.model_for`). ``task``: a :class:`ReachTask` or ``"thesis"`` /
    ``"goal"``; ``targets``: default the thesis target, or random reachable targets of the model.
    ``dict_observation``: the goal-conditioned dict observation (``task="goal"`` then has steps
    that do not shrink near the target), for ``HerReplayBuffer``. Example::

        from stable_baselines3 import SAC, HerReplayBuffer

        env = make_vec_env("cc", "goal", n_envs=8, seed=0, dict_observation=True)
        model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, learning_starts=800)
    """
    if isinstance(model, str):
        model = model_for(model)
    if isinstance(task, str):
        task = ReachTask.named(task, goal_conditioned=dict_observation)
    if targets is None:
        if task.kind == "thesis":
            targets = FixedTarget(tuple(thesis_target(model)))
        else:
            targets = ReachableTargets(model, task.n_cables, task.max_displacement)
    return ModelVecEnv(model, task, targets, n_envs=n_envs, seed=seed, dict_observation=dict_observation)
