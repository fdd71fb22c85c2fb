"""Training an RL agent: the environment a preset trains on, the episode log and the run.

:func:`train_agent` builds the preset's stable-baselines3 model (:func:`~.agents.build_model`) on
:func:`training_env` (batched on the model for noise-free model robots, else the robot itself),
learns with a progress bar and returns the :class:`~.agents.Agent` and its :class:`EpisodeLog`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from tendonlab.control.rl.agents import DEFAULT_PRESET, Agent, AgentPreset, build_model, get_preset
from tendonlab.control.rl.env import ReachEnv, base_frame_model, thesis_target
from tendonlab.control.rl.targets import FixedTarget, MixedTargets, ReachableTargets
from tendonlab.control.rl.vec_env import ModelVecEnv
from tendonlab.progress import Progress
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import SimulatedRobot

__all__ = ["EpisodeLog", "train_agent", "training_env"]

log = logging.getLogger(__name__)


@dataclass
class EpisodeLog:
    """One finished training episode: when it ended (``timestep``), its return ``ret``, its final
    tip-to-target distance ``final_mm`` (mm) and its ``length`` (steps).

    Examples
    --------
    >>> from dataclasses import replace
    >>> preset = get_preset("thesis-dqn")
    >>> tiny = replace(preset, net_arch=(8,), hyper={**preset.hyper, "learning_starts": 1000})
    >>> agent, episodes = train_agent(tiny, timesteps=420, progress=False)   # one episode of 400 steps
    >>> len(episodes), episodes[0].timestep, episodes[0].length
    (1, 400, 400)
    """

    timestep: int
    ret: float
    final_mm: float
    length: int


def _callbacks(total: int, progress: bool, episodes: list[EpisodeLog], max_episodes: int | None):
    from stable_baselines3.common.callbacks import BaseCallback

    class Recorder(BaseCallback):
        """Logs each finished episode and shows the progress; stops after ``max_episodes``."""

        def _on_training_start(self) -> None:
            n = self.training_env.num_envs
            self._ret = np.zeros(n)
            self._len = np.zeros(n, dtype=int)
            self._bar = Progress(total, desc="train rl", unit="step", enabled=progress)

        def _on_step(self) -> bool:
            rewards = self.locals["rewards"]
            dones = self.locals["dones"]
            infos = self.locals["infos"]
            self._ret += rewards
            self._len += 1
            for i in np.flatnonzero(dones):
                episodes.append(EpisodeLog(int(self.num_timesteps), float(self._ret[i]), float(infos[i].get("distance", np.nan)), int(self._len[i])))
                self._ret[i] = 0.0
                self._len[i] = 0
            self._bar.update(self.training_env.num_envs)
            if dones.any() and episodes:
                recent = episodes[-50:]
                self._bar.set_postfix(episodes=len(episodes), final_mm=f"{np.median([e.final_mm for e in recent]):.3g}")
            if max_episodes is not None and len(episodes) >= max_episodes:
                return False
            return True

        def _on_training_end(self) -> None:
            self._bar.close()

    return Recorder()


def training_env(preset: AgentPreset, robot=None, *, seed: int = 0, n_envs: int | None = None):
    """The environment a preset trains on: batched on the model for noise-free model robots,
    else the robot itself (one episode at a time, every command through ``Robot.move``).

    Examples
    --------
    >>> env, where = training_env(get_preset("goal-sac"))                 # default robot: cc
    >>> type(env).__name__, env.num_envs, where
    ('ModelVecEnv', 8, 'batched model')
    >>> env, where = training_env(get_preset("goal-sac"), make_robot("sim:structure1", seed=0))
    >>> type(env).__name__, where                                          # a noisy robot: one episode at a time
    ('DummyVecEnv', 'robot sim:structure1')
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    robot = robot if robot is not None else make_robot("cc")
    task = preset.reach_task()
    model = base_frame_model(robot)
    if preset.targets == "fixed":
        targets = FixedTarget(tuple(thesis_target(model)))
    elif model is not None and preset.targets == "mixed":
        targets = MixedTargets(model, task.n_cables, task.max_displacement)
    elif model is not None:
        targets = ReachableTargets(model, task.n_cables, task.max_displacement)
    else:
        raise ValueError(f"preset {preset.name} draws targets from a model; robot {robot.name} has none in its frame")
    noise_free = isinstance(robot, SimulatedRobot) and all(
        v == 0 for k, v in asdict(robot.nonideal).items() if k != "sag_direction"
    )
    if model is not None and noise_free:
        return ModelVecEnv(model, task, targets, n_envs=n_envs or preset.n_envs, seed=seed), "batched model"
    env = ReachEnv(robot, task, targets)
    env.reset(seed=seed)
    return DummyVecEnv([lambda: env]), f"robot {robot.name}"


def train_agent(
    preset: AgentPreset | str = DEFAULT_PRESET,
    *,
    robot=None,
    timesteps: int | None = None,
    seed: int = 0,
    progress: bool = True,
    threads: int | None = 1,
    callback=None,
    tensorboard_log: str | None = None,
) -> tuple[Agent, list[EpisodeLog]]:
    """Train a preset; returns the agent and its episode log.

    ``threads``: torch CPU threads for the run (1 is fastest for these small networks on a shared
    machine); the previous setting is restored afterwards. ``callback``: an SB3 callback (a
    ``BaseCallback``, a list of them, or a function of ``(locals, globals)``) called beside the
    episode recorder; returning False stops training. ``tensorboard_log``: a folder for SB3's
    TensorBoard logs (needs the ``tensorboard`` package). Example::

        from stable_baselines3.common.callbacks import CheckpointCallback

        agent, episodes = train_agent("goal-sac", timesteps=5000, progress=False,
                                      callback=CheckpointCallback(1000, "runs/ckpt"), tensorboard_log="runs/tb")
    """
    import torch

    preset = get_preset(preset) if isinstance(preset, str) else preset
    if timesteps is not None:
        if timesteps < 1:
            raise ValueError(f"timesteps must be >= 1, got {timesteps}")
        preset = replace(preset, timesteps=int(timesteps))
    env, where = training_env(preset, robot, seed=seed)
    old_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        model = build_model(preset, env, seed, tensorboard_log=tensorboard_log)
        episodes: list[EpisodeLog] = []
        callbacks = [_callbacks(preset.timesteps, progress, episodes, preset.max_episodes)]
        if callback is not None:
            callbacks.extend(callback if isinstance(callback, list) else [callback])
        started = time.perf_counter()
        log.info("train rl: preset %s on %s, %d steps, seed %d", preset.name, where, preset.timesteps, seed)
        model.learn(total_timesteps=preset.timesteps, callback=callbacks, tb_log_name=preset.name)
        seconds = time.perf_counter() - started
    finally:
        torch.set_num_threads(old_threads)
    recent = [e.final_mm for e in episodes[-50:]]
    log.info("train rl: %d steps, %d episodes in %.1f s%s", model.num_timesteps, len(episodes), seconds,
             f"; median final distance of the last {len(recent)} episodes {np.median(recent):.3g} mm" if recent else "")
    summary = {
        "timesteps": int(model.num_timesteps),
        "episodes": len(episodes),
        "wall_time_s": round(seconds, 2),
        "trained_on": where,
        "seed": seed,
    }
    agent = Agent(preset, model, summary=summary, config={"preset": preset.name, "seed": seed, "timesteps": preset.timesteps})
    return agent, episodes
