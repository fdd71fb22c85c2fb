"""Reinforcement-learning control: the thesis's reaching MDP (section 4.2) and agents on it.

* :mod:`.mdp`      the MDP (actions, rails, observations, rewards), batch-first
* :mod:`.env`      the Gymnasium environment on any Robot; ids ``tendonlab/ThesisReach-v0``,
  ``tendonlab/GoalReach-v0`` (registered by :mod:`tendonlab.gym_plugin`)
* :mod:`.vec_env`  the same MDP on a kinematic model, batched, for fast training:
  :func:`make_vec_env`
* :mod:`.targets`  target samplers (fixed, reachable set, point sets)
* :mod:`.agents`   presets (``thesis-dqn``, ``goal-sac``), the Agent, save / load
* :mod:`.training` the environment a preset trains on and :func:`train_agent`
* :mod:`.protocol` a training run of ``tendonlab train rl`` and the evaluation of its agent
* :mod:`.controller` the ``agent:PATH`` controller (closed-loop rollouts on a robot)
* :mod:`.frames`   the rotation between the agent's frame and a tracker frame

``gymnasium.make("tendonlab/GoalReach-v0")`` works without importing this package (see
:mod:`tendonlab.gym_plugin`); importing it registers the ids too (a registry entry, no other
work). :func:`make_vec_env`, :class:`ModelVecEnv` and :func:`train_agent` need
stable-baselines3 and load on first use. Example::

    from tendonlab.control.rl import make_vec_env, train_agent

    env = make_vec_env("cc", task="goal", n_envs=8, seed=0)     # SB3 VecEnv on the model
    agent, episodes = train_agent("goal-sac", timesteps=2000, progress=False)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tendonlab._lazy import lazy_names
from tendonlab.control.rl.env import ENV_IDS, ReachEnv, thesis_target
from tendonlab.control.rl.mdp import ReachTask, keep_on_rails, thesis_actions
from tendonlab.control.rl.targets import FixedTarget, PointSetTargets, ReachableTargets, TargetSampler
from tendonlab.gym_plugin import register_envs

register_envs()

#: Public names that need stable-baselines3 (torch), loaded on first use.
_LAZY = {
    "ModelVecEnv": "tendonlab.control.rl.vec_env",
    "make_vec_env": "tendonlab.control.rl.vec_env",
    "train_agent": "tendonlab.control.rl.training",
}

__all__ = [
    "ENV_IDS",
    "FixedTarget",
    "ModelVecEnv",
    "PointSetTargets",
    "ReachEnv",
    "ReachTask",
    "ReachableTargets",
    "TargetSampler",
    "keep_on_rails",
    "make_vec_env",
    "register_envs",
    "thesis_actions",
    "thesis_target",
    "train_agent",
]

__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY)

if TYPE_CHECKING:  # for type checkers and IDEs: the lazy names, imported eagerly
    from tendonlab.control.rl.training import train_agent
    from tendonlab.control.rl.vec_env import ModelVecEnv, make_vec_env
