"""A Gymnasium environment of tendonlab trained with stable-baselines3, then evaluated.

`gym.make("tendonlab/GoalReach-v0")` needs no tendonlab import (an installed tendonlab registers
its ids with Gymnasium); `tendonlab.control.rl.make_vec_env` is the fast batched version of the
same task on a noise-free model, which is what SAC trains on here.

    python examples/gymnasium_sb3.py --steps 20000
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.env_checker import check_env


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="SAC training steps (default 20,000)")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes (default 20)")
    parser.add_argument("--quick", action="store_true", help="600 steps and 3 episodes: shows the API, learns little")
    args = parser.parse_args(argv)
    steps, episodes = (600, 3) if args.quick else (args.steps, args.episodes)

    import tendonlab.control.rl as rl  # registers the ids in an editable install; harmless otherwise

    env = gym.make("tendonlab/GoalReach-v0", robot="sim:structure1", robot_options={"seed": 0})
    check_env(env.unwrapped)                                   # SB3's checker
    print(f"{env.spec.id}: observation {env.observation_space.shape}, action {env.action_space.shape}, "
          f"{env.spec.max_episode_steps} steps an episode")

    train_env = rl.make_vec_env("cc", "goal", n_envs=8, seed=0)   # 8 episodes as one numpy batch
    agent = SAC("MlpPolicy", train_env, seed=0, learning_starts=200, verbose=0)
    agent.learn(total_timesteps=steps)

    finals = []
    for episode in range(episodes):
        obs, info = env.reset(seed=100 + episode)
        done = False
        while not done:
            action, _ = agent.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        finals.append(float(info["distance"]))                # mm, tip to target
    print(f"after {steps:,} SAC steps: mean final distance {np.mean(finals):.3f} mm over {episodes} episodes "
          f"on the simulated structure 1")


if __name__ == "__main__":
    main()
