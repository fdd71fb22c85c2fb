"""SAC with hindsight experience replay (SB3's HerReplayBuffer) on the goal-conditioned dict env.

    python benchmarks/her_sac.py [--timesteps 60000] [--eval-every 10000] [--seed 0] [--out runs/her-sac]

Trains ``SAC("MultiInputPolicy", make_vec_env("cc", "goal", dict_observation=True), replay_buffer_class=HerReplayBuffer)``
on the constant-curvature model (8 batched episodes of 100 steps; goals are tips and targets in
mm, steps of at most 0.5 mm per cable that do not shrink near the target, so that relabelled
goals describe transitions the robot could have made) and evaluates the deterministic policy from
home on 100 random reachable targets of the model (a generator of its own, seed 12345): the
final distance after the 100 steps of an episode. Prints one JSON object (the learning curve,
the final errors, the wall time and the machine load); with ``--out`` also writes it and the
policy (SB3's zip) there.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback

from tendonlab.control.rl import ReachableTargets, ReachTask, make_vec_env
from tendonlab.kinematics import ConstantCurvature
from tendonlab.metrics import error_stats

EVAL_SEED = 12345


def rollout(policy, model, task: ReachTask, targets: np.ndarray) -> np.ndarray:
    """Final distances ``(N,)`` mm of the deterministic ``policy`` from home to ``targets`` on
    ``model``: the dict MDP of ``make_vec_env(..., dict_observation=True)``, all rows at once."""
    d = np.zeros((len(targets), task.n_cables))
    tips = np.asarray(model.forward(d), dtype=float)
    for _ in range(task.max_steps):
        actions, _ = policy.predict(task.observe_goals(tips, targets, d), deterministic=True)
        d, _ = task.apply(d, task.deltas(actions, targets - tips))
        tips = np.asarray(model.forward(d), dtype=float)
    return np.linalg.norm(targets - tips, axis=1)


class Evaluate(BaseCallback):
    """Evaluates the policy every ``every`` steps; keeps the learning curve."""

    def __init__(self, every: int, targets: np.ndarray, task: ReachTask, model) -> None:
        super().__init__()
        self.every, self.targets, self.task, self.cc = every, targets, task, model
        self.curve: list[dict] = []
        self.started = time.perf_counter()
        self._next = every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.every
            self.record()
        return True

    def record(self) -> None:
        err = rollout(self.model, self.cc, self.task, self.targets)
        stats = error_stats(err, within=(0.5,))
        self.curve.append(
            {
                "timesteps": int(self.num_timesteps),
                "wall_s": round(time.perf_counter() - self.started, 1),
                "load": [round(v, 2) for v in os.getloadavg()],
                **{k: round(v, 4) for k, v in stats.items()},
            }
        )
        print(json.dumps(self.curve[-1]), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=60_000, help="environment steps (all 8 episodes together)")
    parser.add_argument("--eval-every", type=int, default=10_000, help="evaluate on the 100 targets every N steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--step-max", type=float, default=0.5, help="largest step per cable per action, mm")
    parser.add_argument("--gamma", type=float, default=0.9)
    parser.add_argument("--out", help="folder for result.json and the SB3 policy (refuses an existing result)")
    args = parser.parse_args()
    if args.out and (Path(args.out) / "result.json").exists():
        parser.error(f"{Path(args.out) / 'result.json'} exists already; choose another --out")
    torch.set_num_threads(1)
    cc = ConstantCurvature()
    task = ReachTask.goal(shrink_min=1.0, step_max=args.step_max)
    env = make_vec_env(cc, task, n_envs=8, seed=args.seed, dict_observation=True)
    targets = ReachableTargets(cc).sample(np.random.default_rng(EVAL_SEED), 100)
    sac = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_rate=1e-3,
        buffer_size=300_000,
        batch_size=256,
        learning_starts=2000,
        gamma=args.gamma,
        tau=0.01,
        train_freq=1,
        gradient_steps=2,
        policy_kwargs={"net_arch": [256, 256], "activation_fn": torch.nn.ReLU},
        seed=args.seed,
        device="cpu",
    )
    evaluate = Evaluate(args.eval_every, targets, task, cc)
    load_before = os.getloadavg()
    started = time.perf_counter()
    sac.learn(total_timesteps=args.timesteps, callback=evaluate)
    seconds = time.perf_counter() - started
    if not evaluate.curve or evaluate.curve[-1]["timesteps"] != sac.num_timesteps:
        evaluate.record()
    err = rollout(sac, cc, task, targets)
    result = {
        "command": "python benchmarks/her_sac.py " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v is not None),
        "date": time.strftime("%Y-%m-%d"),
        "load_before": [round(v, 2) for v in load_before],
        "load_after": [round(v, 2) for v in os.getloadavg()],
        "cpus": os.cpu_count(),
        "timesteps": int(sac.num_timesteps),
        "train_wall_s": round(seconds, 1),
        "final": {k: round(v, 4) for k, v in error_stats(err, quantiles=(0.9,), within=(0.5,)).items()},
        "curve": evaluate.curve,
    }
    print(json.dumps(result, indent=2))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "result.json").write_text(json.dumps(result, indent=2) + "\n")
        sac.save(out / "policy")


if __name__ == "__main__":
    main()
