"""Reinforcement-learning control: the thesis's reaching MDP (section 4.2) and agents on it.

* :mod:`.mdp`      the MDP (actions, rails, observations, rewards), batch-first
* :mod:`.env`      the Gymnasium environment on any Robot; ids ``tendonlab/ThesisReach-v0``,
  ``tendonlab/GoalReach-v0``
* :mod:`.vec_env`  the same MDP on a kinematic model, batched, for fast training
* :mod:`.targets`  target samplers (fixed, reachable set, point sets)
* :mod:`.agents`   presets (``thesis-dqn``, ``goal-sac``), the Agent, save / load
* :mod:`.training` the environment a preset trains on and :func:`~.training.train_agent`
* :mod:`.protocol` a training run of ``tendonlab train rl`` and the evaluation of its agent
* :mod:`.controller` the ``agent:PATH`` controller (closed-loop rollouts on a robot)
* :mod:`.frames`   the rotation between the agent's frame and a tracker frame

Importing this package registers the Gymnasium ids (a registry entry, no other work), so
``gymnasium.make("tendonlab.control.rl:tendonlab/GoalReach-v0")`` works as Gymnasium intends.
"""

from tendonlab.control.rl.env import ENV_IDS, ReachEnv, register_envs, thesis_target
from tendonlab.control.rl.mdp import ReachTask, keep_on_rails, thesis_actions
from tendonlab.control.rl.targets import FixedTarget, PointSetTargets, ReachableTargets, TargetSampler

register_envs()

__all__ = [
    "ENV_IDS",
    "FixedTarget",
    "PointSetTargets",
    "ReachEnv",
    "ReachTask",
    "ReachableTargets",
    "TargetSampler",
    "keep_on_rails",
    "register_envs",
    "thesis_actions",
    "thesis_target",
]
