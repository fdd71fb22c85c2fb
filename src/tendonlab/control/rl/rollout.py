"""Greedy rollouts of an agent, batched on a model (fast evaluation, ``predict``, ``reach_many``).

The rollout on a robot, one command at a time through ``Robot.move``, is
:meth:`tendonlab.control.rl.controller.AgentController.reach`; this batched form gives the same
commands on a noise-free model (tested) and is used where many targets are evaluated on a model.
"""

from __future__ import annotations

import numpy as np

from tendonlab.control.base import BatchReach
from tendonlab.kinematics.base import ForwardMap


def rollout_on_model(agent, model: ForwardMap, targets, *, budget: int, stop_mm: float) -> BatchReach:
    """Run ``agent`` greedily from home towards each target ``(N, 3)`` mm on ``model``.

    A row stops when its distance is below ``stop_mm`` or after ``budget`` steps. Returns the
    final commands ``(N, n)`` mm, final tips ``(N, 3)`` mm and steps taken ``(N,)``.

    Examples
    --------
    >>> from dataclasses import replace
    >>> from tendonlab.control.rl.agents import get_preset
    >>> from tendonlab.control.rl.training import train_agent
    >>> preset = get_preset("goal-sac")
    >>> tiny = replace(preset, net_arch=(16, 16), n_envs=2, hyper={**preset.hyper, "learning_starts": 1000, "buffer_size": 1000})
    >>> agent, episodes = train_agent(tiny, timesteps=16, progress=False)   # 16 steps: an untrained policy, fast
    >>> from tendonlab import ConstantCurvature
    >>> model = ConstantCurvature()
    >>> targets = model.forward(np.array([[2.0, 0, 0], [0, 0, 0]]))       # (2, 3) mm; the second is home
    >>> batch = rollout_on_model(agent, model, targets, budget=4, stop_mm=0.1)
    >>> batch.commands.shape, batch.tips.shape, batch.steps             # home is reached at once
    ((2, 3), (2, 3), array([4, 0]))
    """
    task = agent.task
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    n = len(targets)
    d = np.zeros((n, task.n_cables))
    tips = np.asarray(model.forward(d), dtype=float).reshape(n, 3)
    steps = np.zeros(n, dtype=np.int64)
    active = np.linalg.norm(targets - tips, axis=1) >= stop_mm
    for _ in range(budget):
        rows = np.flatnonzero(active)
        if len(rows) == 0:
            break
        err = targets[rows] - tips[rows]
        actions = agent.act(task.observe(err, d[rows]))
        new, _ = task.apply(d[rows], task.deltas(actions, err))
        d[rows] = new
        tips[rows] = np.asarray(model.forward(new), dtype=float).reshape(len(rows), 3)
        steps[rows] += 1
        active[rows] = np.linalg.norm(targets[rows] - tips[rows], axis=1) >= stop_mm
    return BatchReach(d, tips, steps)
